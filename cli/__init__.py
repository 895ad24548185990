"""The ``shape-transfer`` command line.

Local commands (run, contacts, evaluate, segment, export-frame) call the solver directly; remote commands
(submit, status, download) talk to the HTTP service. Invalid input exits 2
with one line on stderr.
"""
import argparse
import sys

from pydantic import ValidationError

from solver.errors import InputError, field_error

EXIT_INVALID = 2


def build_parser() -> argparse.ArgumentParser:
    from cli import character, contacts, evaluate, local, remote
    parser = argparse.ArgumentParser(prog="shape-transfer", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    local.register(sub)
    contacts.register(sub)
    evaluate.register(sub)
    character.register(sub)
    remote.register(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, ValidationError):  # the solver's options, from --options and the flags
        exc = field_error(exc, "options", sep=": ")
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (InputError, ValidationError) as exc:
        print(f"shape-transfer: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INVALID
    except KeyboardInterrupt:
        return 130
