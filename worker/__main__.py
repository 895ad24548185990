"""``python -m worker``: one RQ worker on the service's queue, configured by the SHAPE_TRANSFER_ settings.

Scale by starting more of them, on this machine or others that share Redis
and the storage (the folder, or with storage=s3 the bucket). SIGTERM finishes the current job then exits (RQ's
warm shutdown); a second SIGTERM or a SIGKILL abandons it, and a live
worker (or the API) retries or fails it within seconds. A Redis outage does
not end it: it waits for Redis and works on (worker.rq_worker.work_supervised).
"""
import argparse
import importlib
import os
import secrets
import socket

from worker.threads import use_one_thread

use_one_thread()  # before numpy and libigl load: scale with worker processes, not library threads

import numpy as np  # noqa: E402

import worker.jobs  # noqa: F401,E402 -- imported once here so every forked horse starts with the solver loaded
import worker.sequence_jobs  # noqa: F401,E402 -- the same for the chunk and assembly jobs
from jobstore.settings import get_settings  # noqa: E402
from solver.io.usd import usd_bytes  # noqa: E402
from worker.rq_worker import TransferWorker, work_supervised, worker_connection  # noqa: E402

# modules the jobs import on first use (the command line needs them only for some outputs)
LAZY_IMPORTS = ("pxr.Usd", "pxr.UsdGeom", "pxr.Sdf", "pxr.Vt", "pxr.Gf", "scipy.signal", "scipy.spatial",
                "pygltflib")


def warm_up() -> None:
    """Load, in the worker before it forks any work horse, what the jobs would otherwise load in every horse:
    a horse forgets what it loads when it exits. usd-core's import and plug-in registry (its first stage) cost
    0.19 s of CPU in each job that wrote a .usdc, scipy.signal's import 0.33 s in each sequence assembly; a
    single-pose job's writing went from 0.45 to 0.22 s of CPU with them loaded (bench/throughput.py)."""
    for name in LAZY_IMPORTS:
        importlib.import_module(name)
    usd_bytes(np.eye(3), np.array([[0, 1, 2]]))  # the first stage loads the plug-ins


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m worker", description=__doc__.splitlines()[0])
    parser.add_argument("--name", help="worker name, unique among live and recently dead workers "
                                       "(default: host-pid-random)")
    parser.add_argument("--burst", action="store_true", help="exit once the queue is empty")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    warm_up()
    s = get_settings()
    interval = s.worker_maintenance_interval_s
    w = TransferWorker([s.queue_name], connection=worker_connection(s.redis_url, s.worker_redis_retry_s),
                       name=args.name or f"{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(3)}",
                       maintenance_interval=interval, job_monitoring_interval=s.worker_heartbeat_interval_s,
                       worker_ttl=max(interval + 15, 30), heartbeat_grace_s=s.worker_heartbeat_grace_s,
                       default_result_ttl=s.result_ttl_s)
    work_supervised(w, burst=args.burst, logging_level=args.log_level)


if __name__ == "__main__":
    main()
