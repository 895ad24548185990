"""One thread of computation per process: call ``use_one_thread()`` before numpy or libigl is first imported.

Workers scale with processes, one per core, so a library's own threads only contend with the other
workers:

- numpy's OpenBLAS threads spin on the solver's small dense products without shortening a transfer (4.0 s
  either way, 7.6 s of CPU against 4.9 s), so two workers on two cores ran no faster than one.
- libigl's ``parallel_for`` (fast winding numbers) splits every call over all cores and waits for the
  slowest thread: two solves side by side on two cores took 9 % more wall time than CPU time with it
  (4.16–4.33 s for 3.81–3.98 s), none more with one thread each, while a solve alone gains nothing from it
  (3.74 against 3.67 s).
"""
import os

VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "IGL_NUM_THREADS")


def use_one_thread() -> None:
    """Set each thread-count variable to 1 unless the environment already sets it."""
    for var in VARIABLES:
        os.environ.setdefault(var, "1")
