"""`mvpose`: the one command-line tool for humans.

Each subcommand lives in its own module under ``mvpose_ros.cli`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a
callable taking the parsed arguments and returning an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from mvpose_ros import __version__
from mvpose_ros.errors import MvposeError

__all__ = ["main", "build_parser"]

#: Subcommand modules, in the order `mvpose --help` lists them.
SUBCOMMAND_MODULES = (
    "mvpose_ros.cli.calib",
    "mvpose_ros.cli.import_checkpoint",
    "mvpose_ros.cli.convert",
    "mvpose_ros.cli.priors",
    "mvpose_ros.cli.lift",
    "mvpose_ros.cli.eval",
    "mvpose_ros.cli.demo",
    "mvpose_ros.cli.run",
    "mvpose_ros.cli.live",
    "mvpose_ros.cli.train",
    "mvpose_ros.cli.harvest",
    "mvpose_ros.cli.adapt",
    "mvpose_ros.cli.quality",
    "mvpose_ros.cli.detect",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="mvpose",
        description="Multi-view 3D human pose: cross-view fusion and recursive pictorial structures.",
    )
    parser.add_argument("--version", action="version", version=f"mvpose {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in SUBCOMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; user errors print one line and exit 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except MvposeError as exc:
        print(f"mvpose {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # a bug, not bad input: still one line unless the user asks for the traceback
        if os.environ.get("MVPOSE_DEBUG"):
            raise
        print(f"mvpose {args.command}: internal error: {type(exc).__name__}: {exc} "
              "(set MVPOSE_DEBUG=1 for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
