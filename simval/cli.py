"""The ``simval`` command line. Each command is a module of ``simval.commands`` exposing
``add_parser(subparsers)``; heavy imports happen inside the command, so ``simval --help`` stays fast."""

from __future__ import annotations

import argparse
import sys

from simval import __version__
from simval.commands import bench, generate, preview, run, score, sweep, train

# Commands in the order `simval --help` lists them. Add a module here to add a command.
COMMAND_MODULES = (run, sweep, preview, generate, score, train, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="simval",
        description="Simulation-in-the-loop validation of LiDAR-camera perception for a wheelchair robot.",
    )
    parser.add_argument("--version", action="version", version=f"simval {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:  # bad input: one clear line, no traceback
        print(f"simval {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # disk full, permission denied while writing: name the file
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"simval {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
