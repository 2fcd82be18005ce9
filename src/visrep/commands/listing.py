"""``visrep list``: presets, envs, agents, encoders, objectives, augmentations."""

from __future__ import annotations

import argparse

from visrep import config, registry


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", nargs="?", default="all",
                        choices=["all", "presets", "env", "agent", "encoder", "objective", "augment"])


def main(args: argparse.Namespace) -> int:
    if args.what in ("all", "presets"):
        print("presets:")
        for name in config.list_presets():
            print(f"  {name}{_describe(name)}")
    for section in ("env", "agent", "encoder", "objective"):
        if args.what in ("all", section):
            print(f"{section}s: {', '.join(registry.names(section))}")
    if args.what in ("all", "augment"):
        from visrep import augment

        print(f"augmentations: {', '.join(augment.AUGMENTATIONS)}")
    return 0


def _describe(name: str) -> str:
    import yaml

    data = yaml.safe_load(config.find_preset(name).read_text()) or {}
    return f"  — {data['description']}" if data.get("description") else ""
