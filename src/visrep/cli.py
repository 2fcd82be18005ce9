"""``visrep`` command line. Each subcommand lives in its own module exposing
``add_arguments(parser)`` and ``main(args) -> int``; this table wires them lazily."""

from __future__ import annotations

import argparse
import os
import sys

from visrep import registry

DESCRIPTION = ("visrep: state representation learning for visual RL and imitation. "
               "`visrep COMMAND -h` for a command's options; `visrep list` for presets.")

# subcommand -> (module, one-line help). Modules are imported only when their command runs,
# except for building --help, which imports none of them.
COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("visrep.commands.train", "train an agent: visrep train [PRESET] [key=value ...] | --resume RUN_DIR"),
    "eval": ("visrep.commands.evaluate", "evaluate a run's latest checkpoint: visrep eval RUN_DIR [episodes=N]"),
    "list": ("visrep.commands.listing", "list presets, envs, agents, encoders, objectives"),
    "doctor": ("visrep.commands.doctor", "check rendering backends, torch threads and bf16 support"),
    "report": ("visrep.commands.report", "learning curves (mean ± std over seeds) and a table of final returns"),
    "bench": ("visrep.commands.bench", "benchmarks side by side: visrep bench NAME [--json] (`-h` lists them)"),
    "collect": ("visrep.commands.collect", "collect a frame dataset from a policy or a training run"),
    "pretrain": ("visrep.commands.pretrain", "pretrain an encoder with an objective on a frame dataset"),
    "snapshots": ("visrep.commands.snapshots", "episode snapshot strip tinted by reward, as a PNG"),
    "sweep": ("visrep.commands.sweep", "resumable grid of presets × overrides × seeds: visrep sweep debug --seeds 1-3"),
    "analyze": ("visrep.commands.analyze", "imitation figures (study Figs. 9-11): visrep analyze RUN_DIR [--out DIR]"),
    "reproduce": ("visrep.commands.reproduce", "sweep + report behind a study table: visrep reproduce ITEM"),
    "expert": ("visrep.commands.expert", "train a state expert, record its demos: visrep expert PRESET | --from RUN"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = argparse.ArgumentParser(prog="visrep", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    name = argv[0]
    if name not in COMMANDS:
        from visrep.config import close_match_hint

        print(f"visrep: unknown command '{name}'{close_match_hint(name, COMMANDS)}; "
              f"choose one of: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    module = registry.resolve(f"{COMMANDS[name][0]}:add_arguments").__module__
    command_parser = argparse.ArgumentParser(prog=f"visrep {name}", description=COMMANDS[name][1])
    registry.resolve(f"{module}:add_arguments")(command_parser)
    args = command_parser.parse_args(argv[1:])
    if name != "bench":  # the bench measures the default allocator first, then tunes it itself
        from visrep.allocator import tune_malloc

        tune_malloc()
    try:
        return int(registry.resolve(f"{module}:main")(args) or 0)
    except USER_ERRORS as err:  # bad input: one line naming cause and fix (VISREP_DEBUG=1: traceback)
        if os.environ.get("VISREP_DEBUG"):
            raise
        print(f"visrep {name}: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}", file=sys.stderr)
        return 2


def _user_errors() -> tuple[type[BaseException], ...]:
    from visrep.checkpoint import CheckpointError
    from visrep.config import ConfigError

    # OSError: an unwritable or full output folder (ENOSPC, EACCES) names the file in one line
    errors: list[type[BaseException]] = [ConfigError, CheckpointError, OSError, ImportError,
                                         FloatingPointError, ValueError]
    try:
        from visrep.data.datasets import DatasetError

        errors.append(DatasetError)
    except ImportError:
        pass
    return tuple(errors)


USER_ERRORS = _user_errors()


if __name__ == "__main__":
    sys.exit(main())
