"""``compressor-fmu``: command-line interface of the project.

One function per subcommand, each registered on the subparsers by an
``add_<name>_command(subparsers)`` function; the handler receives the parsed
arguments and returns the exit code. To add a subcommand, write both and list
the registration function in ``COMMANDS``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional, Sequence


# ---------------------------------------------------------------------- build
def cmd_build(args: argparse.Namespace) -> int:
    from .build import build_all, write_interface_doc

    try:
        fmus = build_all(args.out_dir, force=args.force, log=print)
    except (RuntimeError, OSError, ValueError) as exc:
        print(f"compressor-fmu build: {exc}", file=sys.stderr)
        return 1
    if args.docs:
        for fmu in fmus:
            if fmu.stem == "CompressorDynamics":
                print(f"wrote: {write_interface_doc(fmu, args.docs)}")
    return 0


def add_build_command(subparsers) -> None:
    p = subparsers.add_parser("build", help="build the product FMUs (skips those whose sources did not change)",
                              description="Build every product FMU of fmu_src/ into OUT_DIR.")
    p.add_argument("-o", "--out-dir", type=Path, default=Path("build"), help="output folder (default: build)")
    p.add_argument("-f", "--force", action="store_true", help="rebuild even if up to date")
    p.add_argument("--docs", type=Path, metavar="MD",
                   help="also write the CompressorDynamics interface document (e.g. docs/fmu_interface.md)")
    p.set_defaults(handler=cmd_build)


COMMANDS = (add_build_command,)


# ---------------------------------------------------------------------- entry point
def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="compressor-fmu",
        description="Build and run the compressor dynamics FMUs (Kurka, Izuka & Paulino 2012).")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for register in COMMANDS:
        register(subparsers)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    if getattr(args, "handler", None) is None:
        parser.print_help()
        return 2
    return int(args.handler(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
