"""Job folders as objects of an S3-compatible bucket (AWS S3, SeaweedFS, MinIO), through boto3.

The layout is the local folder's (jobstore.storage), under ``<prefix>`` in the bucket: ``jobs/<id>/job.json``,
``jobs/<id>/inputs/...``, results, snapshots, chunks. Uploads are still streamed into and validated in the
local ``storage_dir/incoming/<id>/``; ``commit`` then puts every file, job.json last. A PutObject replaces an
object whole (a reader gets the old or the new content), and every writer writes a job's data before its
record, so once job.json says ``finished`` every result object is there, as with the folder's renames.

An outage of the store (it refuses connections, times out, answers 5xx) is raised as StorageUnavailable by every
operation. Each request rides out a blip with botocore's own retries, within timeouts that bound a store that
never answers; a worker's storage (``patience_s``) also waits out a longer outage, operation by operation, with
backoff; the API's answers at once (503). See docs/service.md, "Object storage".
"""
import copy
import functools
import json
import logging
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import boto3
from boto3.exceptions import RetriesExceededError, S3UploadFailedError
from botocore.config import Config
from botocore.exceptions import BotoCoreError, ClientError, HTTPClientError, IncompleteReadError
from botocore.exceptions import ConnectionError as EndpointUnreachable
from redis import Redis
from redis.exceptions import LockError, RedisError

from jobstore.records import JobRecord
from jobstore.storage import Storage, StorageUnavailable, is_job_id

log = logging.getLogger(__name__)

# S3 answers these codes for a missing key or bucket (HeadObject has no body, hence the bare status)
_MISSING = {"NoSuchKey", "404", "NotFound"}
_DELETE_BATCH = 1000  # DeleteObjects takes at most 1000 keys
# one request: botocore's standard retries ride out a blip (3 attempts, under 0.2 s of jittered backoff between
# them), and the timeouts bound a store that takes connections but never answers (stopped, its disk hung)
_REQUESTS = {"retries": {"mode": "standard", "max_attempts": 3}, "connect_timeout": 2, "read_timeout": 10}
# the readiness probe and best-effort writes: one attempt, so an answer (or none) within about 2 s
_PROBES = {"retries": {"mode": "standard", "max_attempts": 1}, "connect_timeout": 1, "read_timeout": 1}
CHECK_CACHE_S = 1.0  # /readyz pollers share one probe of the bucket a second
_FIRST_WAIT_S, _LONGEST_WAIT_S = 1.0, 10.0  # the backoff between tries of an operation waited out


def is_outage(exc: BaseException) -> bool:
    """Whether ``exc`` says the store did not answer, so that the same request may succeed later: a connection
    refused, reset or timed out, a body cut short, a 5xx (InternalError, SlowDown), also inside the wrappers of
    boto3's transfers. A 4xx (a missing key, a refused signature) is the request's own fault, not an outage."""
    if isinstance(exc, (EndpointUnreachable, HTTPClientError, IncompleteReadError, RetriesExceededError)):
        return True  # RetriesExceededError: download_file's retries of a body cut short ran out
    if isinstance(exc, ClientError):
        return exc.response.get("ResponseMetadata", {}).get("HTTPStatusCode", 0) >= 500
    if isinstance(exc, S3UploadFailedError):  # upload_file's wrapper of a ClientError, raised while handling it
        return exc.__context__ is not None and is_outage(exc.__context__)
    return False


def _translated(call: Callable, *args, **kwargs):
    """``call(*args, **kwargs)``, an outage of the store raised as StorageUnavailable (callers need not know
    botocore's exceptions), anything else as it is."""
    try:
        return call(*args, **kwargs)
    except Exception as exc:
        if is_outage(exc):
            raise StorageUnavailable(f"{type(exc).__name__}: {exc}") from exc
        raise


def _waited_out(call: Callable, what: str, patience_s: float):
    """``call()``'s value, a StorageUnavailable tried again after 1, 2, 4 ... 10 s, the last try when
    ``patience_s`` has passed since the first failure (each wait logged as a warning), then raised, naming the
    setting."""
    wait, deadline = _FIRST_WAIT_S, None
    while True:
        try:
            return call()
        except StorageUnavailable as exc:
            now = time.monotonic()
            deadline = deadline or now + patience_s
            if now >= deadline:
                raise StorageUnavailable(f"{exc} (still after {patience_s:g} s of retries, storage_retry_s)") from exc
            pause = min(wait, deadline - now)
            log.warning("%s: the object store is unavailable (%s); trying again in %.3g s", what, exc, pause)
            time.sleep(pause)
            wait = min(2 * wait, _LONGEST_WAIT_S)


def _store_operation(method):
    """An S3Storage operation: an outage raised as StorageUnavailable, and waited out for the storage's
    ``patience_s`` (S3Storage._patiently)."""
    @functools.wraps(method)
    def operation(self: "S3Storage", *args, **kwargs):
        what = " ".join([method.__name__, *(a for a in args if isinstance(a, str))])  # the job id, the file
        return self._patiently(what, lambda: _translated(method, self, *args, **kwargs))
    return operation


class S3Storage(Storage):
    """The jobs of one deployment in ``bucket`` under ``prefix``; ``root`` is this machine's local folder
    (incoming/ for uploads being staged, scratch/ for inputs downloaded for a reader)."""

    local = False

    def __init__(self, root: Path, client, bucket: str, prefix: str = "", redis: Redis | None = None,
                 lock_prefix: str = "shape-transfer", probe=None, patience_s: float = 0.0):
        """``probe``: a client of one quick attempt (check, best_effort; default ``client``); ``patience_s``: how
        long an operation waits out an outage (a worker's storage_retry_s; 0, the API's: not at all)."""
        super().__init__(root)
        self.client, self.probe, self.bucket = client, probe or client, bucket
        self.prefix = prefix.strip("/") + "/" if prefix.strip("/") else ""
        self.redis, self.lock_prefix = redis, lock_prefix  # the record locks (update_record)
        self.patience_s = patience_s
        self._waiting = threading.local()  # whether this thread is inside an operation being waited out
        self._checked: tuple[float, str | None] = (-CHECK_CACHE_S, None)  # (when, check()'s answer)

    @classmethod
    def from_settings(cls, settings, patient: bool = False) -> "S3Storage":
        """The bucket of ``settings`` (s3_endpoint_url, s3_bucket, s3_prefix, keys; unset keys: boto3's own
        chain, AWS_ACCESS_KEY_ID or an instance role). Path-style addressing, which SeaweedFS and MinIO need.
        ``patient``: operations wait out an outage for storage_retry_s (a worker's)."""
        secret = settings.s3_secret_access_key
        session = boto3.session.Session()

        def client(timeouts: dict):
            return session.client(
                "s3", endpoint_url=settings.s3_endpoint_url, region_name=settings.s3_region,
                aws_access_key_id=settings.s3_access_key_id,
                aws_secret_access_key=secret.get_secret_value() if secret else None,
                config=Config(s3={"addressing_style": "path"}, max_pool_connections=32, **timeouts))
        redis = Redis.from_url(settings.redis_url, socket_timeout=10, socket_connect_timeout=1)
        return cls(settings.storage_dir, client(_REQUESTS), settings.s3_bucket, settings.s3_prefix, redis,
                   settings.queue_name, probe=client(_PROBES),
                   patience_s=settings.storage_retry_s if patient else 0.0)

    def _patiently(self, what: str, call: Callable):
        """``call()``'s value, an outage waited out for patience_s (_waited_out). Only the outermost operation
        waits: update_record's read and write inside it are tried once, so its record lock is released and taken
        again between tries, not held through the outage."""
        if self.patience_s <= 0 or getattr(self._waiting, "active", False):
            return call()
        self._waiting.active = True
        try:
            return _waited_out(call, what, self.patience_s)
        finally:
            self._waiting.active = False

    def check(self) -> str | None:
        """Why the bucket cannot be used now (a HEAD of it failed or took over about 2 s), None when it can;
        kept CHECK_CACHE_S, so pollers of /readyz cost the store one request a second."""
        now = time.monotonic()
        if now - self._checked[0] >= CHECK_CACHE_S:
            self._checked = (now, self._probe_bucket())
        return self._checked[1]

    def _probe_bucket(self) -> str | None:
        try:
            self.probe.head_bucket(Bucket=self.bucket)
        except (BotoCoreError, ClientError) as exc:  # down, or refusing us: either way no job can be stored
            return f"the object store is unavailable ({type(exc).__name__}: {exc})"
        return None

    def best_effort(self) -> "S3Storage":
        """This bucket through the probe's client (one attempt, 1 s timeouts), never waiting: a write that a later
        one supersedes fails within about 2 s of an outage instead of stalling the solve."""
        quick = copy.copy(self)
        quick.client, quick.patience_s = self.probe, 0.0
        return quick

    # -- keys -----------------------------------------------------------------
    def key(self, job_id: str, name: str = "") -> str:
        """Object key of file ``name`` of the job (``name=""``: the job's key prefix, ending in /)."""
        if not is_job_id(job_id):
            raise ValueError(f"not a job id: {job_id!r}")
        return f"{self.prefix}jobs/{job_id}/{name}"

    def _keys(self, prefix: str) -> Iterator[str]:
        for page in self.client.get_paginator("list_objects_v2").paginate(Bucket=self.bucket, Prefix=prefix):
            yield from (obj["Key"] for obj in page.get("Contents", []))

    def _get(self, key: str) -> bytes | None:
        try:
            return self.client.get_object(Bucket=self.bucket, Key=key)["Body"].read()
        except ClientError as exc:
            if exc.response["Error"]["Code"] in _MISSING:
                return None
            raise

    def _put(self, key: str, data: bytes) -> None:
        self.client.put_object(Bucket=self.bucket, Key=key, Body=data)

    def _delete(self, keys: list[str]) -> None:
        for start in range(0, len(keys), _DELETE_BATCH):
            batch = keys[start:start + _DELETE_BATCH]
            self.client.delete_objects(Bucket=self.bucket, Delete={"Objects": [{"Key": k} for k in batch],
                                                                    "Quiet": True})

    @property
    def where(self) -> str:
        return f"s3://{self.bucket}/{self.prefix}jobs/"

    @_store_operation
    def ensure_ready(self) -> None:
        """Create the bucket if it does not exist (an API does at its start)."""
        try:
            self.client.head_bucket(Bucket=self.bucket)
        except ClientError as exc:
            if exc.response["Error"]["Code"] not in _MISSING | {"NoSuchBucket"}:
                raise
            self.client.create_bucket(Bucket=self.bucket)

    # -- the Storage operations on objects --------------------------------------
    @_store_operation
    def commit(self, job_id: str) -> str:
        """Put every file of the validated staging folder, job.json last (the job appears once it is whole),
        then remove the folder; the job's key prefix."""
        staging = self.incoming / job_id
        files = sorted(p for p in staging.rglob("*") if p.is_file() and p.name != "job.json")
        for path in [*files, staging / "job.json"]:
            self.client.upload_file(str(path), self.bucket, self.key(job_id, path.relative_to(staging).as_posix()))
        shutil.rmtree(staging, ignore_errors=True)
        return self.key(job_id)

    @_store_operation
    def remove(self, job_id: str) -> None:
        """Remove the job's objects: its record first (the job is gone for every reader at once)."""
        record = self.key(job_id, "job.json")
        self._delete([record])
        self._delete([k for k in self._keys(self.key(job_id)) if k != record])

    @_store_operation
    def discard_chunks(self, job_id: str) -> None:
        self._delete(list(self._keys(self.key(job_id, "chunks/"))))

    @_store_operation
    def read_record(self, job_id: str) -> JobRecord | None:
        data = self._get(self.key(job_id, "job.json"))
        try:
            return None if data is None else JobRecord.model_validate_json(data)
        except ValueError:
            return None

    @_store_operation
    def update_record(self, job_id: str, **changes) -> JobRecord | None:
        """Storage.update_record under a Redis lock per job instead of flock (API, workers and failure
        callbacks on any machine may write at once; S3 has no lock of its own). While Redis does not answer,
        or past 30 s of waiting, the write goes ahead unlocked: JobRecord.advanced still never reverses the
        final status it reads."""
        lock = acquired = None
        if self.redis is not None:
            lock = self.redis.lock(f"{self.lock_prefix}:record-lock:{job_id}", timeout=30, blocking_timeout=30)
            try:
                acquired = lock.acquire()
            except RedisError:
                acquired = False
        try:
            return self._advance(job_id, changes)
        finally:
            if acquired:
                try:
                    lock.release()
                except (RedisError, LockError):  # expired meanwhile, or Redis went away: nothing to undo
                    pass

    @_store_operation
    def write_record(self, record: JobRecord, folder: Path | None = None) -> None:
        if folder is not None:  # still being staged: a local file
            return super().write_record(record, folder)
        self._put(self.key(record.id, "job.json"), record.model_dump_json(indent=1).encode())

    @_store_operation
    def write_json(self, job_id: str, name: str, data, folder: Path | None = None) -> None:
        if folder is not None:
            return super().write_json(job_id, name, data, folder)
        self._put(self.key(job_id, name), json.dumps(data, indent=1, allow_nan=False).encode())

    @_store_operation
    def read_bytes(self, job_id: str, name: str) -> bytes | None:
        return self._get(self.key(job_id, name))

    @_store_operation
    def write_file(self, job_id: str, name: str, data: bytes) -> None:
        self._put(self.key(job_id, name), data)

    @_store_operation
    def exists(self, job_id: str, name: str) -> bool:
        try:
            self.client.head_object(Bucket=self.bucket, Key=self.key(job_id, name))
            return True
        except ClientError as exc:
            if exc.response["Error"]["Code"] in _MISSING:
                return False
            raise

    @_store_operation
    def file(self, job_id: str, name: str) -> bytes | None:
        """The object's bytes (the API sends them; results are a few MB)."""
        return self._get(self.key(job_id, name))

    @_store_operation
    def names(self, job_id: str, folder: str) -> list[str]:
        prefix = self.key(job_id, folder.strip("/") + "/")
        return sorted(k[len(prefix):] for k in self._keys(prefix) if "/" not in k[len(prefix):])

    @contextmanager
    def inputs_folder(self, job_id: str) -> Iterator[Path]:
        """The job's inputs/ downloaded into a fresh folder under scratch/, removed on exit."""
        (self.root / "scratch").mkdir(parents=True, exist_ok=True)
        folder = Path(tempfile.mkdtemp(prefix=f"{job_id}-", dir=self.root / "scratch"))
        try:
            self._download_inputs(job_id, folder)
            yield folder
        finally:
            shutil.rmtree(folder, ignore_errors=True)

    @_store_operation
    def _download_inputs(self, job_id: str, folder: Path) -> None:
        """Every object under the job's inputs/ into ``folder`` (again whole, when an outage is waited out)."""
        prefix = self.key(job_id)
        for key in self._keys(self.key(job_id, "inputs/")):
            target = folder / key[len(prefix):]
            target.parent.mkdir(parents=True, exist_ok=True)
            self.client.download_file(self.bucket, key, str(target))

    @_store_operation
    def copy_input(self, job_id: str, name: str, target: Path) -> None:
        """Download object ``name`` of job ``job_id`` into local file ``target`` (commit puts it back as the new
        job's own object, so removing either job leaves the other whole)."""
        target.parent.mkdir(parents=True, exist_ok=True)
        self.client.download_file(self.bucket, self.key(job_id, name), str(target))

    @_store_operation
    def job_ids(self) -> list[str]:
        """Every job id under jobs/, newest first (one "folder" per job: a listing by delimiter, not of every
        object; a job mid-commit has no record yet, and readers skip it as they skip a folder without one)."""
        prefix = f"{self.prefix}jobs/"
        ids = []
        for page in self.client.get_paginator("list_objects_v2").paginate(Bucket=self.bucket, Prefix=prefix,
                                                                          Delimiter="/"):
            ids += [p["Prefix"][len(prefix):].rstrip("/") for p in page.get("CommonPrefixes", [])]
        return sorted((i for i in ids if is_job_id(i)), reverse=True)
