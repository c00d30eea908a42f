"""The ``demcal`` command line.

Each sub-command lives in its own module of this package and exposes
``register(subparsers)`` (adds its parser, sets ``func``).  Modules are
discovered automatically, so adding a command never touches this file.

Bad input raises :class:`CLIError` (or ``ValueError`` / ``FileNotFoundError``); ``main`` turns it
into a one-line message on stderr and exit code 2.  Any other exception (a ``KeyError`` from a bug)
keeps its traceback.  Shared helpers live in the private module ``_common``.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys


class CLIError(Exception):
    """Bad user input: printed as one line, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="demcal",
        description="DEM contact-parameter calibration: simulate, screen, fit response surfaces, calibrate.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
        sys.stdout.flush()
    except (CLIError, ValueError, FileNotFoundError) as exc:
        # bad input only: a KeyError, IndexError, ... is a bug and keeps its traceback
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"demcal {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader went away (``demcal rsm ... | head``): not an error of ours
        _silence_stdout()
        return 0
    except KeyboardInterrupt:
        # Ctrl-C: one line, as a shell reports it (simulate says itself what its store kept)
        print(f"demcal {args.command}: interrupted (files this command was writing may be incomplete)",
              file=sys.stderr)
        return 130
    return int(rc or 0)


def _silence_stdout():
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - no real stdout (pytest capture)
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
