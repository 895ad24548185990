"""Shared helpers for the solver tests: bundled cases and one cached transfer per (case, options)."""
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

from solver.io.cases import case_inputs, case_options, load_case
from solver.solve.transfer import transfer

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@lru_cache(maxsize=None)
def case(name: str):
    return load_case(EXAMPLES / name)


@lru_cache(maxsize=None)
def inputs(name: str):
    return case_inputs(case(name))


@lru_cache(maxsize=None)
def solved(name: str, preset: str = "default", **overrides):
    """TransferResult of ``name`` with the case's up axis and ground; cached for the session."""
    return transfer(inputs(name), case_options(case(name), preset, **overrides))


def run(*args):
    """Run the installed `shape-transfer` command line; its CompletedProcess (text)."""
    return subprocess.run([str(Path(sys.executable).parent / "shape-transfer"), *map(str, args)], capture_output=True, text=True, timeout=300)
