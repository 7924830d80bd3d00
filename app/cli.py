"""The `lemsoccer` command line: one sub-command per module in app/commands/."""
from __future__ import annotations

import argparse
import importlib
import sys

# Each module in app/commands/ exposes register(subparsers) and sets func on its parser.
COMMANDS = [
    "trace",
    "train",
    "params",
    "gridworld",
    "evaluate",
    "experiment",
    "serve",
    "sweep",
    "lessons",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lemsoccer",
        description="Asada et al. 1996 reproduced: vision-based Q-learning with Learning from Easy Missions.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"app.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"lemsoccer {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
