"""Representation objectives: losses plus the heads, projectors and EMA targets they own."""
