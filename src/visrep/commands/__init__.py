"""CLI subcommands (thin: parse, then call into train/, analysis/, benchmarks)."""
