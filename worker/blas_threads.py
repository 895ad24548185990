"""One BLAS thread per process: call ``use_one_blas_thread()`` before numpy is first imported.

numpy's OpenBLAS threads spin on the solver's small dense products without
shortening a transfer (4.0 s either way, 7.6 s of CPU against 4.9 s), so two
workers on two cores ran no faster than one. Scale with processes instead.
"""
import os

VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def use_one_blas_thread() -> None:
    """Set each BLAS thread-count variable to 1 unless the environment already sets it."""
    for var in VARIABLES:
        os.environ.setdefault(var, "1")
