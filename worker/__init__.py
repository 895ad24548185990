"""The RQ worker: the transfer job function (worker.jobs) and the worker process (python -m worker)."""
