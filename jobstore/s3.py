"""Job folders as objects of an S3-compatible bucket (AWS S3, SeaweedFS, MinIO), through boto3.

The layout is the local folder's (jobstore.storage), under ``<prefix>`` in the bucket: ``jobs/<id>/job.json``,
``jobs/<id>/inputs/...``, results, snapshots, chunks. Uploads are still streamed into and validated in the
local ``storage_dir/incoming/<id>/``; ``commit`` then puts every file, job.json last. A PutObject replaces an
object whole (a reader gets the old or the new content), and every writer writes a job's data before its
record, so once job.json says ``finished`` every result object is there, as with the folder's renames.
"""
import json
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import boto3
from botocore.config import Config
from botocore.exceptions import ClientError
from redis import Redis
from redis.exceptions import LockError, RedisError

from jobstore.records import JobRecord
from jobstore.storage import Storage, is_job_id

# S3 answers these codes for a missing key or bucket (HeadObject has no body, hence the bare status)
_MISSING = {"NoSuchKey", "404", "NotFound"}
_DELETE_BATCH = 1000  # DeleteObjects takes at most 1000 keys


class S3Storage(Storage):
    """The jobs of one deployment in ``bucket`` under ``prefix``; ``root`` is this machine's local folder
    (incoming/ for uploads being staged, scratch/ for inputs downloaded for a reader)."""

    def __init__(self, root: Path, client, bucket: str, prefix: str = "", redis: Redis | None = None,
                 lock_prefix: str = "shape-transfer"):
        super().__init__(root)
        self.client, self.bucket = client, bucket
        self.prefix = prefix.strip("/") + "/" if prefix.strip("/") else ""
        self.redis, self.lock_prefix = redis, lock_prefix  # the record locks (update_record)

    @classmethod
    def from_settings(cls, settings) -> "S3Storage":
        """The bucket of ``settings`` (s3_endpoint_url, s3_bucket, s3_prefix, keys; unset keys: boto3's own
        chain, AWS_ACCESS_KEY_ID or an instance role). Path-style addressing, which SeaweedFS and MinIO need."""
        secret = settings.s3_secret_access_key
        client = boto3.session.Session().client(
            "s3", endpoint_url=settings.s3_endpoint_url, region_name=settings.s3_region,
            aws_access_key_id=settings.s3_access_key_id,
            aws_secret_access_key=secret.get_secret_value() if secret else None,
            config=Config(s3={"addressing_style": "path"}, retries={"mode": "standard", "max_attempts": 4},
                          connect_timeout=5, read_timeout=60, max_pool_connections=32))
        redis = Redis.from_url(settings.redis_url, socket_timeout=10, socket_connect_timeout=1)
        return cls(settings.storage_dir, client, settings.s3_bucket, settings.s3_prefix, redis, settings.queue_name)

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

    def ensure_ready(self) -> None:
        """Create the bucket if it does not exist (an API does at its start)."""
        try:
            self.client.head_bucket(Bucket=self.bucket)
        except ClientError as exc:
            if exc.response["Error"]["Code"] not in _MISSING | {"NoSuchBucket"}:
                raise
            self.client.create_bucket(Bucket=self.bucket)

    # -- the Storage operations on objects --------------------------------------
    def commit(self, job_id: str) -> str:
        """Put every file of the validated staging folder, job.json last (the job appears once it is whole),
        then remove the folder; the job's key prefix."""
        staging = self.incoming / job_id
        files = sorted(p for p in staging.rglob("*") if p.is_file() and p.name != "job.json")
        for path in [*files, staging / "job.json"]:
            self.client.upload_file(str(path), self.bucket, self.key(job_id, path.relative_to(staging).as_posix()))
        shutil.rmtree(staging, ignore_errors=True)
        return self.key(job_id)

    def remove(self, job_id: str) -> None:
        """Remove the job's objects: its record first (the job is gone for every reader at once)."""
        record = self.key(job_id, "job.json")
        self._delete([record])
        self._delete([k for k in self._keys(self.key(job_id)) if k != record])

    def discard_chunks(self, job_id: str) -> None:
        self._delete(list(self._keys(self.key(job_id, "chunks/"))))

    def read_record(self, job_id: str) -> JobRecord | None:
        data = self._get(self.key(job_id, "job.json"))
        try:
            return None if data is None else JobRecord.model_validate_json(data)
        except ValueError:
            return None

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

    def write_record(self, record: JobRecord, folder: Path | None = None) -> None:
        if folder is not None:  # still being staged: a local file
            return super().write_record(record, folder)
        self._put(self.key(record.id, "job.json"), record.model_dump_json(indent=1).encode())

    def write_json(self, job_id: str, name: str, data, folder: Path | None = None) -> None:
        if folder is not None:
            return super().write_json(job_id, name, data, folder)
        self._put(self.key(job_id, name), json.dumps(data, indent=1).encode())

    def read_bytes(self, job_id: str, name: str) -> bytes | None:
        return self._get(self.key(job_id, name))

    def write_file(self, job_id: str, name: str, data: bytes) -> None:
        self._put(self.key(job_id, name), data)

    def exists(self, job_id: str, name: str) -> bool:
        try:
            self.client.head_object(Bucket=self.bucket, Key=self.key(job_id, name))
            return True
        except ClientError as exc:
            if exc.response["Error"]["Code"] in _MISSING:
                return False
            raise

    def file(self, job_id: str, name: str) -> bytes | None:
        """The object's bytes (the API sends them; results are a few MB)."""
        return self._get(self.key(job_id, name))

    def names(self, job_id: str, folder: str) -> list[str]:
        prefix = self.key(job_id, folder.strip("/") + "/")
        return sorted(k[len(prefix):] for k in self._keys(prefix) if "/" not in k[len(prefix):])

    @contextmanager
    def inputs_folder(self, job_id: str) -> Iterator[Path]:
        """The job's inputs/ downloaded into a fresh folder under scratch/, removed on exit."""
        (self.root / "scratch").mkdir(parents=True, exist_ok=True)
        folder = Path(tempfile.mkdtemp(prefix=f"{job_id}-", dir=self.root / "scratch"))
        try:
            prefix = self.key(job_id)
            for key in self._keys(self.key(job_id, "inputs/")):
                target = folder / key[len(prefix):]
                target.parent.mkdir(parents=True, exist_ok=True)
                self.client.download_file(self.bucket, key, str(target))
            yield folder
        finally:
            shutil.rmtree(folder, ignore_errors=True)

    def copy_input(self, job_id: str, name: str, target: Path) -> None:
        """Download object ``name`` of job ``job_id`` into local file ``target`` (commit puts it back as the new
        job's own object, so removing either job leaves the other whole)."""
        target.parent.mkdir(parents=True, exist_ok=True)
        self.client.download_file(self.bucket, self.key(job_id, name), str(target))

    def job_ids(self) -> list[str]:
        """Every job id under jobs/, newest first (one "folder" per job: a listing by delimiter, not of every
        object; a job mid-commit has no record yet, and readers skip it as they skip a folder without one)."""
        prefix = f"{self.prefix}jobs/"
        ids = []
        for page in self.client.get_paginator("list_objects_v2").paginate(Bucket=self.bucket, Prefix=prefix,
                                                                          Delimiter="/"):
            ids += [p["Prefix"][len(prefix):].rstrip("/") for p in page.get("CommonPrefixes", [])]
        return sorted((i for i in ids if is_job_id(i)), reverse=True)
