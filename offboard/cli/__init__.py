"""The ``quad-offboard`` command: ``simulate``, ``check``, ``vehicle``, ``fly``, ``plot``, ``monitor``,
``robustness``, ``tune``.

Each subcommand lives in its own module here and exposes ``register(subparsers)``; the
parser it adds sets ``func(args) -> int``. Bad input raises ``InputError`` and exits 2 with
its message; an aborted flight raises ``FlightAborted`` and exits 1.
"""

from __future__ import annotations

import argparse
import functools
import gc
import importlib
import sys

from offboard.errors import FlightAborted, InputError

SUBCOMMAND_MODULES = ("simulate", "check", "plot", "vehicle", "fly", "monitor", "robustness", "tune")


@functools.cache
def build_parser() -> argparse.ArgumentParser:
    """The command line's parser, built once per process (9 ms here): parsing leaves it as it
    was, and a tool that calls :func:`main` thousands of times (``tools/fuzz_inputs.py``) would
    otherwise spend most of its time building it."""
    parser = argparse.ArgumentParser(
        prog="quad-offboard",
        description="Fly a quadrotor with the paper's nonlinear control laws over MAVLink.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(f"offboard.cli.{name}")
        except ModuleNotFoundError as error:
            if error.name == f"offboard.cli.{name}":
                continue  # subcommand not built yet
            raise
        module.register(subparsers)
    return parser


def freeze_startup_heap() -> None:
    """Move every object alive after start-up out of the cyclic collector's reach. The imports
    (numpy, scipy, pydantic, numba, pymavlink) leave ~130,000 tracked objects, and one full
    collection of them takes 50-200 ms: a stall of 0.2-0.8 s of vehicle time at --speed 4 in
    the middle of a flight. After this a full collection walks only what the flight made."""
    gc.collect()
    gc.freeze()


def one_line(message: str) -> str:
    """A message of several lines (a law's gain errors list one per line) as one line."""
    return "; ".join(part.strip() for part in message.splitlines() if part.strip())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as error:
        print(f"quad-offboard {args.command}: error: {one_line(str(error))}", file=sys.stderr)
        return InputError.exit_code
    except FlightAborted as error:
        print(f"quad-offboard {args.command}: aborted: {error}", file=sys.stderr)
        return FlightAborted.exit_code
    except KeyboardInterrupt:
        print(f"quad-offboard {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
