"""Job folders in the storage directory, and their atomic writes.

``Storage`` keeps the jobs in a local folder (the embedded default); ``jobstore.s3.S3Storage`` keeps the same
layout as objects of an S3-compatible bucket, so API and workers on many machines share no file system
(``jobstore.backends.open_storage`` picks one from the settings). Uploads are always staged in the local folder.

Layout (``storage_dir``, or ``<prefix>`` in the bucket)::

    incoming/<id>/         uploads being streamed in; renamed to jobs/<id> once valid
    jobs/<id>/job.json     the durable JobRecord
    jobs/<id>/inputs/      the uploaded files (source_rest.obj, ..., segmentation.json)
    jobs/<id>/contacts.json  the source pose's contact groups, listed at submit (one-pose jobs)
    jobs/<id>/result.glb|.obj|.ply, energy.json, report.json   written by the worker

Every file is written by temporary file + rename, so a reader sees either the
old or the new content, never half a file; job.json is written last, so once
it says ``finished`` every result file is complete.
"""
import fcntl
import json
import os
import re
import secrets
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

from solver.io.meshes import write_bytes_atomic

from jobstore.records import JobRecord

RECORD_LOCK = ".job.lock"  # flock()ed around every read-change-write of job.json
_ID = re.compile(r"^[0-9]{8}T[0-9]{6}-[0-9a-f]{10}$")


def new_job_id() -> str:
    """Time-sortable, unguessable id: UTC timestamp + 40 random bits."""
    return f"{datetime.now(timezone.utc):%Y%m%dT%H%M%S}-{secrets.token_hex(5)}"


def job_id_time(job_id: str) -> datetime:
    """When the job was created, to the second (UTC): new_job_id's timestamp."""
    return datetime.strptime(job_id[:15], "%Y%m%dT%H%M%S").replace(tzinfo=timezone.utc)


def is_job_id(value: str) -> bool:
    """True for strings new_job_id could have made (so no path tricks reach the file system)."""
    return bool(_ID.match(value))


class StorageUnavailable(Exception):
    """The job store did not answer (a connection refused, reset or timed out; a 5xx): an outage that may end,
    unlike a missing file. The API answers it 503 not_ready; a worker skips a progress write and waits out the
    outage for anything else (jobstore.s3.S3Storage raises it)."""


class Storage:
    """The storage directory of one deployment."""

    # its reads are this machine's file reads, quick enough for the API's event loop (an S3 store's are not)
    local = True

    def __init__(self, root: Path):
        self.root = Path(root)
        self.jobs = self.root / "jobs"
        self.incoming = self.root / "incoming"

    @property
    def where(self) -> str:
        """Where the jobs are, for messages."""
        return str(self.jobs)

    def ensure_ready(self) -> None:
        """Create what the jobs need before an API's first submission: nothing here (folders appear with the
        first job); S3Storage creates its bucket if it does not exist."""

    def check(self) -> str | None:
        """Why jobs cannot be read or written now, for /readyz; None when they can. The folder always can: a
        failing disk is not an outage to wait out. S3Storage asks its bucket."""
        return None

    def best_effort(self) -> "Storage":
        """This storage for writes that a later one supersedes (the partial energy.json): each tried once and
        quickly, never waiting out an outage. The folder's writes are so already."""
        return self

    def job_dir(self, job_id: str) -> Path:
        if not is_job_id(job_id):
            raise ValueError(f"not a job id: {job_id!r}")
        return self.jobs / job_id

    def staging_dir(self, job_id: str) -> Path:
        """A fresh folder for the uploads of a job being submitted."""
        path = self.incoming / job_id
        (path / "inputs").mkdir(parents=True)
        return path

    def commit(self, job_id: str) -> Path:
        """Move a validated staging folder into jobs/ (one rename: the job appears whole)."""
        self.jobs.mkdir(parents=True, exist_ok=True)
        target = self.job_dir(job_id)
        (self.incoming / job_id).rename(target)
        return target

    def discard(self, job_id: str) -> None:
        """Remove a staging folder after a refused submission."""
        shutil.rmtree(self.incoming / job_id, ignore_errors=True)

    def sweep_incoming(self, older_than_s: float) -> list[str]:
        """Remove the staging folders not touched for ``older_than_s`` seconds (an API that died mid-upload
        leaves its folder behind; younger ones may be another API's uploads in flight): their names."""
        if not self.incoming.is_dir():
            return []
        cutoff = time.time() - older_than_s
        stale = [p for p in self.incoming.iterdir() if p.is_dir() and p.stat().st_mtime < cutoff]
        for path in stale:
            shutil.rmtree(path, ignore_errors=True)
        return sorted(p.name for p in stale)

    def remove(self, job_id: str) -> None:
        """Remove a job's folder: its record first (the job is gone for every reader at once), then its files."""
        folder = self.job_dir(job_id)
        (folder / "job.json").unlink(missing_ok=True)
        shutil.rmtree(folder, ignore_errors=True)

    def discard_chunks(self, job_id: str) -> None:
        """Remove a sequence job's per-chunk raw results once its result is assembled (two thirds of the
        job's files, and nothing reads them after)."""
        shutil.rmtree(self.job_dir(job_id) / "chunks", ignore_errors=True)

    def read_record(self, job_id: str) -> JobRecord | None:
        try:
            return JobRecord.model_validate_json(self.job_dir(job_id).joinpath("job.json").read_bytes())
        except (FileNotFoundError, ValueError):
            return None

    def write_record(self, record: JobRecord, folder: Path | None = None) -> None:
        """Write job.json atomically (into ``folder`` while the job is still being staged)."""
        folder = folder or self.job_dir(record.id)
        write_bytes_atomic(folder / "job.json", record.model_dump_json(indent=1).encode())

    def update_record(self, job_id: str, **changes) -> JobRecord | None:
        """Read, change and rewrite job.json under the job's lock (API, workers and failure callbacks may
        write at once); the record as it stands after, None if the job has no record. Changes that would move
        it backwards (JobRecord.advanced: a terminal status is final) leave it as it is: callers check the
        returned status."""
        try:
            lock = open(self.job_dir(job_id) / RECORD_LOCK, "a")
        except FileNotFoundError:  # no such job (or purged meanwhile)
            return None
        with lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when closed
            return self._advance(job_id, changes)

    def _advance(self, job_id: str, changes: dict) -> JobRecord | None:
        """The read-change-write of update_record, run under the job's lock."""
        record = self.read_record(job_id)
        if record is None:
            return None
        updated = record.advanced(**changes)
        if updated is not record:
            self.write_record(updated)
        return updated

    def write_json(self, job_id: str, name: str, data, folder: Path | None = None) -> None:
        """Write ``data`` as JSON file ``name`` of the job (into ``folder`` while it is still being staged)."""
        write_bytes_atomic((folder or self.job_dir(job_id)) / name, json.dumps(data, indent=1, allow_nan=False).encode())

    def read_json(self, job_id: str, name: str):
        data = self.read_bytes(job_id, name)
        return None if data is None else json.loads(data)

    def read_bytes(self, job_id: str, name: str) -> bytes | None:
        """Content of file ``name`` (``chunks/0.npz``) of the job; None if it has none."""
        path = self.job_dir(job_id) / name
        return path.read_bytes() if path.is_file() else None

    def write_file(self, job_id: str, name: str, data: bytes) -> None:
        write_bytes_atomic(self.job_dir(job_id) / name, data)

    def exists(self, job_id: str, name: str) -> bool:
        return (self.job_dir(job_id) / name).is_file()

    def file(self, job_id: str, name: str) -> Path | bytes | None:
        """File ``name`` of the job to send: its path here (served from disk); S3Storage gives its bytes."""
        path = self.job_dir(job_id) / name
        return path if path.is_file() else None

    def names(self, job_id: str, folder: str) -> list[str]:
        """Names of the files in sub-folder ``folder`` (``snapshots``) of the job, sorted."""
        path = self.job_dir(job_id) / folder
        return sorted(p.name for p in path.iterdir() if p.is_file()) if path.is_dir() else []

    @contextmanager
    def inputs_folder(self, job_id: str) -> Iterator[Path]:
        """A local folder with the job's ``inputs/`` for the readers of jobstore.inputs: the job's own folder
        here; S3Storage downloads them into a scratch folder, removed on exit."""
        yield self.job_dir(job_id)

    def copy_input(self, job_id: str, name: str, target: Path) -> None:
        """Give local file ``target`` (in a staging folder) the content of file ``name`` of job ``job_id``: a
        hard link where the file system allows (no second copy; every file here is replaced by rename, never
        rewritten in place, and removing one job's folder leaves the other's link), else a copy."""
        source = self.job_dir(job_id) / name
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(source, target)
        except OSError:  # another file system, or one without hard links
            shutil.copyfile(source, target)

    def job_ids(self) -> list[str]:
        """Every committed job id, newest first."""
        if not self.jobs.exists():
            return []
        return sorted((p.name for p in self.jobs.iterdir() if is_job_id(p.name)), reverse=True)


def utcnow() -> datetime:
    return datetime.now(timezone.utc)
