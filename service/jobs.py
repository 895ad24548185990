"""What the routes do with jobs: submit, read, list, cancel, and find their results.

Routes stay thin: each one calls one method here. Nothing here touches
geometry; inputs are validated by the solver's own functions (jobstore.inputs).
"""
import csv
import io
import re
from datetime import datetime, timedelta
from pathlib import Path

from redis.exceptions import RedisError
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request

from solver.errors import InputError
from solver.options import TransferOptions

from jobstore.index import JobIndex
from jobstore.inputs import (START_FILE, TEMPLATE_RESULT, example_defaults, find_example, input_kind, input_mesh_glb,
                             listed_contact_groups, rerun_defaults, resolve_options)
from jobstore.queue import JobQueue
from jobstore.records import RESULT_FORMATS, TERMINAL, JobRecord
from jobstore.sequences import (FRAMES_FIELD, SEQUENCE_RESULT_FORMATS, VERTEX_GLB, cancel_parts, enqueue_sequence,
                                sequence_record, source_frames_glb)
from jobstore.settings import Settings
from jobstore.storage import Storage, is_job_id, job_id_time, new_job_id, utcnow
from service.errors import ApiError
from service.schemas import ContactGroups, EnergyCurves, Highlights, JobList, JobStatus, SnapshotList
from service.status import job_status, sequence_status
from service.uploads import ReceivedForm, discard_staging, receive_form


class Jobs:
    """Jobs of one deployment: its settings, storage folder and queue."""

    def __init__(self, settings: Settings, storage: Storage, queue: JobQueue):
        self.settings, self.storage, self.queue = settings, storage, queue
        self.index = JobIndex(queue.redis, settings.queue_name)

    # -- submit ---------------------------------------------------------------
    async def submit(self, request: Request, owner: str | None) -> JobStatus:
        """Stream, validate, store and enqueue one submission; nothing is queued unless all of it is valid."""
        job_id = new_job_id()
        staging = self.storage.staging_dir(job_id)
        try:
            form = await receive_form(request, staging / "inputs", self.settings)
            record = await run_in_threadpool(self._stored_record, job_id, staging, form, owner)
        except BaseException:
            await discard_staging(self.storage, job_id)
            raise
        try:
            self.index.add(record)
            if record.kind == "sequence":
                enqueue_sequence(self.queue, record)
            else:
                self.queue.enqueue(job_id)
        except RedisError as exc:
            await run_in_threadpool(self.storage.remove, job_id)
            try:
                self.index.remove(job_id, owner)
            except RedisError:
                pass  # the rebuild after a lost Redis starts from the folders, where the job no longer is
            raise ApiError(503, f"the job queue is unavailable ({exc})") from None
        return self._status(record)

    def _stored_record(self, job_id: str, staging: Path, form: ReceivedForm, owner: str | None) -> JobRecord:
        """The validated record of the submission, written and its folder committed (off the event loop: on S3 the
        commit uploads every input)."""
        record = self._validated_record(job_id, staging, form, owner)
        record.max_attempts = self.settings.retries + 1
        self.storage.write_record(record, staging)
        self.storage.commit(job_id)
        return record

    def _validated_record(self, job_id: str, staging: Path, form: ReceivedForm, owner: str | None) -> JobRecord:
        examples_dir, limits = self.settings.examples_dir, self.settings.input_limits
        example = form.text.get("example") or None
        try:
            # which fields go together: solver.io.inputs.INPUT_KINDS (a bundled example's kind from its folder)
            example_kind = None if example is None else "any" if form.files or form.text.get("from_job") else \
                find_example(examples_dir, example)[0]
            kind = input_kind(form.files, example_kind, [f for f in ("sequence",) if form.text.get(f)],
                              from_job=bool(form.text.get("from_job")), alternative=" (or give example=<name>)")
            if kind == "from_job":
                return self._rerun_record(job_id, staging, form, owner)
            options = resolve_options(form.text.get("options"), example_defaults(examples_dir, example) if example
                                      else {})
            if kind != "pose":
                return sequence_record(job_id, staging, form, owner, options, utcnow(), examples_dir, example, limits)
            record = JobRecord(id=job_id, owner=owner, created_at=utcnow(), example=example, files=form.files,
                               uploaded_names=form.uploaded_names, options=options.model_dump(mode="json"))
            self._store_contact_groups(staging, record, options)
        except InputError as exc:
            raise ApiError.from_input_error(exc, form.uploaded_names) from None
        return record

    def _rerun_record(self, job_id: str, staging: Path, form: ReceivedForm, owner: str | None) -> JobRecord:
        """The record of a from_job submission: finished one-pose job ``from_job``'s inputs (shared into
        ``staging``, so either job's folder can go without breaking the other), its options with the form's
        over them, and its result as the start (inputs/START_FILE)."""
        from_job = form.text["from_job"]
        earlier = self.record(from_job, owner, field="from_job")
        if earlier.kind == "sequence":
            raise ApiError(422, f"job '{from_job}' is a sequence job: only one-pose jobs are re-solved from a result",
                           field="from_job")
        if earlier.status != "finished" or not self.storage.exists(from_job, "result.ply"):
            raise ApiError(409, f"job '{from_job}' is {self._status(earlier).status}: it can be re-solved from once "
                                "it has finished", field="from_job")
        for name in earlier.files.values():
            self.storage.copy_input(from_job, f"inputs/{name}", staging / "inputs" / name)
        # a target of another topology: the result on the template, which the re-solve starts from
        start = TEMPLATE_RESULT if self.storage.exists(from_job, TEMPLATE_RESULT) else "result.ply"
        self.storage.copy_input(from_job, start, staging / "inputs" / START_FILE)
        try:
            text = form.text.get("options")
            options = resolve_options(text, rerun_defaults(earlier.options, text))
            record = JobRecord(id=job_id, owner=owner, created_at=utcnow(), example=earlier.example,
                               files=earlier.files, uploaded_names=earlier.uploaded_names,
                               options=options.model_dump(mode="json"), from_job=from_job)
            # the inputs again: the example may have been removed since, and the groups follow the new options
            self._store_contact_groups(staging, record, options)
        except InputError as exc:
            raise ApiError.from_input_error(exc, earlier.uploaded_names) from None
        return record

    def _store_contact_groups(self, staging: Path, record: JobRecord, options: TransferOptions) -> None:
        """The source pose's contact groups with the job's options (what GET .../contacts answers until the result
        has its own), each with its vertex_ids, into the staging folder; InputError for an input the solver
        refuses, or 'options.contacts.drop'/'.keep' for a group or part pair the pose does not have, so that
        nothing is queued."""
        groups = listed_contact_groups(staging, record, self.settings.examples_dir, options,
                                       self.settings.input_limits)
        self.storage.write_json(record.id, "contacts.json", groups, folder=staging)

    # -- read -----------------------------------------------------------------
    def record(self, job_id: str, owner: str | None, field: str | None = None) -> JobRecord:
        """The job's record, or 404 if there is none or it belongs to another key (naming ``field``, the form
        field that gave the id, if any)."""
        record = self.storage.read_record(job_id) if is_job_id(job_id) else None
        if record is None or record.owner != owner:
            raise ApiError(404, f"no job '{job_id}'", field=field)
        return record

    def status(self, job_id: str, owner: str | None) -> JobStatus:
        return self._status(self.record(job_id, owner))

    async def status_async(self, job_id: str, owner: str | None) -> JobStatus:
        """status() for GET /v1/jobs/{id}, the read every poller repeats: a running one-pose job (the common
        case under load) is answered on the event loop, its record read from disk and its RQ job and cancel
        flag in one redis.asyncio round trip; a terminal one from its record; anything else (queued,
        sequences, a reap due, a state change to record) by _status in the threadpool, as before. A store that
        is not this machine's disk (S3) is read in the threadpool: a slow or dead store holds no other request."""
        if not self.storage.local:
            return await run_in_threadpool(self.status, job_id, owner)
        record = self.record(job_id, owner)
        if record.kind == "pose" and record.status in TERMINAL:
            return job_status(record, None, self.storage)
        if record.kind == "pose" and not self.queue.reap_due():
            try:
                rq_job, cancel = await self.queue.fetch_with_cancel_async(record.id)
            except RedisError as exc:
                raise ApiError(503, f"the job queue is unavailable ({exc})") from None
            if rq_job is not None and record.status == "running" and rq_job.get_status(refresh=False) == "started":
                return job_status(record, rq_job, self.storage, cancel)
        return await run_in_threadpool(self._status, record)

    def _status(self, record: JobRecord) -> JobStatus:
        if record.kind == "sequence":
            try:
                cancel = record.status not in TERMINAL and self.queue.cancel_requested(record.id)
                return sequence_status(record, self.queue, self.storage, cancel)
            except RedisError as exc:
                raise ApiError(503, f"the job queue is unavailable ({exc})") from None
        if record.status in TERMINAL:
            return job_status(record, None, self.storage)
        try:
            if self.queue.reap_abandoned():
                record = self.storage.read_record(record.id) or record  # the reaper may have just updated it
            rq_job, cancel = self.queue.fetch_with_cancel(record.id)
        except RedisError as exc:
            raise ApiError(503, f"the job queue is unavailable ({exc})") from None
        return job_status(record, rq_job, self.storage, cancel)

    def recent(self, owner: str | None, limit: int, offset: int) -> JobList:
        """Recent jobs of ``owner``, newest first: one page of ids from the index (jobstore.index), then only
        that page's records."""
        try:
            self.index.ensure(self.storage)
            ids, total = self.index.page(owner, offset, limit)
            records = [self.storage.read_record(job_id) for job_id in ids]
            for job_id, record in zip(ids, records):
                if record is None:  # its folder was removed by hand
                    self.index.remove(job_id, owner)
        except RedisError as exc:
            raise ApiError(503, f"the job queue is unavailable ({exc})") from None
        page = [r for r in records if r is not None and r.owner == owner]
        more = offset + limit < total
        return JobList(jobs=[self._status(r) for r in page], total=total, limit=limit, offset=offset,
                       next=f"/v1/jobs?limit={limit}&offset={offset + limit}" if more else None)

    # -- cancel ---------------------------------------------------------------
    def cancel(self, job_id: str, owner: str | None) -> JobStatus:
        """Cancel a queued job now, or ask a running one to stop (it does within progress_interval_s)."""
        current = self.status(job_id, owner)
        if current.status == "cancelled":
            return current
        if current.status in TERMINAL:
            raise ApiError(409, f"job is already {current.status}")
        try:
            self.queue.request_cancel(job_id)
            if current.kind == "sequence":
                cancel_parts(self.queue.redis, self.record(job_id, owner))
            rq_job = self.queue.fetch(job_id)
        except RedisError as exc:
            raise ApiError(503, f"the job queue is unavailable ({exc})") from None
        if rq_job is None or rq_job.get_status() == "canceled":
            self.storage.update_record(job_id, status="cancelled", finished_at=utcnow())
        return self.status(job_id, owner)

    def purge(self, job_id: str, owner: str | None) -> None:
        """Remove a finished, failed or cancelled job and every file of it; 409 while it is live (cancel it
        first). A job re-solved from it keeps its own copy of the inputs."""
        current = self.status(job_id, owner)
        if current.status not in TERMINAL:
            raise ApiError(409, f"job is {current.status}: cancel it before removing it")
        self._remove(job_id, owner)

    def _remove(self, job_id: str, owner: str | None) -> None:
        """Take a job off its owner's list, then remove its folder (record first)."""
        try:
            self.index.remove(job_id, owner)
        except RedisError as exc:
            raise ApiError(503, f"the job queue is unavailable ({exc})") from None
        self.storage.remove(job_id)

    # -- retention ------------------------------------------------------------
    def sweep(self, now: datetime | None = None) -> list[str]:
        """Remove every job that ended (finished, failed, cancelled, as GET answers it) more than
        ``retention_hours`` before ``now``: files, record and list entry; the removed ids. Live jobs
        (queued, running) are never removed, however old; nothing is removed when retention_hours is 0.
        A job whose status cannot be read (Redis unreachable) is left for the next sweep."""
        hours = self.settings.retention_hours
        if not hours:
            return []
        cutoff = (now or utcnow()) - timedelta(hours=hours)
        removed = []
        for job_id in self.storage.job_ids():
            if job_id_time(job_id) >= cutoff:  # created after the cutoff: it cannot have ended before it
                continue
            record = self.storage.read_record(job_id)
            if record is None:
                continue
            try:
                status = self._status(record)
            except ApiError:
                continue
            ended = status.finished_at or record.created_at
            if status.status in TERMINAL and ended < cutoff:
                try:
                    self._remove(job_id, record.owner)
                except ApiError:
                    continue
                removed.append(job_id)
        return removed

    # -- results --------------------------------------------------------------
    def energy(self, job_id: str, owner: str | None) -> EnergyCurves:
        """Energy curves: complete once finished, partial while running."""
        self.record(job_id, owner)
        data = self.storage.read_json(job_id, "energy.json")
        if data is None:
            raise ApiError(409, "no energies yet: the job has not started iterating")
        return EnergyCurves.model_validate(data)

    @staticmethod
    def energy_csv(curves: EnergyCurves) -> str:
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        terms = list(curves.terms)
        writer.writerow(["iteration", *terms])
        for i, iteration in enumerate(curves.iterations):
            writer.writerow([iteration, *(repr(curves.terms[t][i]) for t in terms)])
        return out.getvalue()

    def result_file(self, job_id: str, owner: str | None, fmt: str, vertex: bool = False) -> Path | bytes:
        """result.<fmt> of a finished job (Storage.file: a path or the bytes), or with ``vertex`` the vertex
        animation of a sequence delivered on the target's skeleton (VERTEX_GLB; the skeletal one where there is
        none); 409 before that."""
        record = self.record(job_id, owner)
        formats = SEQUENCE_RESULT_FORMATS if record.kind == "sequence" else RESULT_FORMATS
        if fmt not in formats:
            raise ApiError(404, f"a {record.kind} job's results are {', '.join('result.' + f for f in formats)}")
        path = None
        if vertex and fmt == "glb" and record.status == "finished":
            path = self.storage.file(job_id, VERTEX_GLB)
        if path is None:
            path = self.storage.file(job_id, f"result.{fmt}") if record.status == "finished" else None
        if path is None:
            raise ApiError(409, f"job is {self._status(record).status}: the result exists once it has finished")
        return path

    def download_name(self, job_id: str, owner: str | None, fmt: str, what: str = "") -> str:
        """The file name a download of result.<fmt> gets: the example's name or the uploaded target's, then the
        job id (``target-20261215T212837-f29fdb2b9d.glb``), so repeated runs stay apart and say what they are;
        ``what`` names another file of the job after the id (``...-f29fdb2b9d-report.json``)."""
        record = self.record(job_id, owner)
        base = record.example or Path(record.uploaded_names.get("target_rest", "")).stem
        base = re.sub(r"[^A-Za-z0-9_.-]+", "_", base).strip("._")[:60] or "result"
        return f"{base}-{job_id}{'-' + what if what else ''}.{fmt}"

    def _finished(self, job_id: str, owner: str | None) -> JobRecord:
        record = self.record(job_id, owner)
        if record.status != "finished":
            raise ApiError(409, f"job is {self._status(record).status}: this exists once it has finished")
        return record

    def report(self, job_id: str, owner: str | None) -> dict:
        """The quality report of a finished job (report.json, as the worker wrote it); 409 before that."""
        self._finished(job_id, owner)
        data = self.storage.read_json(job_id, "report.json")
        if data is None:
            raise ApiError(404, "this job has no report.json")
        return data

    def highlights(self, job_id: str, owner: str | None) -> Highlights:
        """Per-vertex flags of a finished job's result (highlights.json, written by the worker)."""
        self._finished(job_id, owner)
        data = self.storage.read_json(job_id, "highlights.json")
        if data is None:
            raise ApiError(404, "this job has no highlights (it ran before the worker wrote them)")
        return Highlights.model_validate(data)

    def contact_groups(self, job_id: str, owner: str | None, vertices: bool = False) -> ContactGroups:
        """The source pose's contact groups of a one-pose job: measured on the result once it has finished
        (report.json), else as listed at submit (contacts.json); 409 for a sequence job. ``vertices``: each
        with its vertex_ids (from contacts.json; none for jobs listed before they were kept)."""
        record = self.record(job_id, owner)
        if record.kind == "sequence":
            raise ApiError(409, "a sequence job has no contact groups listing: contact groups are listed for "
                                "one-pose jobs")
        report = self.storage.read_json(job_id, "report.json") if record.status == "finished" else None
        listed = self.storage.read_json(job_id, "contacts.json")
        measured = bool(report and "contact_groups" in report)
        if not measured and listed is None:
            raise ApiError(404, "this job has no contact groups (it was submitted before they were listed)")
        ids = {g["id"]: g.get("vertex_ids") for g in listed or []} if vertices else {}
        groups = [{**g, "vertex_ids": ids.get(g["id"])} for g in (report["contact_groups"] if measured else listed)]
        return ContactGroups(id=job_id, measured=measured, groups=groups)

    def snapshots(self, job_id: str, owner: str | None) -> SnapshotList:
        """Iterations a finished job kept (empty unless options.snapshot_iterations asked for some)."""
        self._finished(job_id, owner)
        stems = [name.removesuffix(".glb") for name in self.storage.names(job_id, "snapshots") if name.endswith(".glb")]
        found = sorted(int(stem) for stem in stems if stem.isdigit())
        return SnapshotList(iterations=found,
                            links={str(i): f"/v1/jobs/{job_id}/snapshots/{i}.glb" for i in found})

    def snapshot_file(self, job_id: str, owner: str | None, iteration: int) -> Path | bytes:
        self._finished(job_id, owner)
        path = self.storage.file(job_id, f"snapshots/{iteration}.glb")
        if path is None:
            raise ApiError(404, f"no snapshot of iteration {iteration} (GET /v1/jobs/{job_id}/snapshots lists them)")
        return path

    def input_glb(self, job_id: str, owner: str | None, field: str) -> Path | bytes:
        """Input mesh ``field`` as GLB, converted once and kept in the job folder (views/<field>.glb); a sequence
        job's ``source_frames`` as an animated GLB. 404 for the field the job's kind has not (a sequence job's
        source_pose, a one-pose job's source_frames)."""
        record = self.record(job_id, owner)
        sequence = record.kind == "sequence"
        if (field == FRAMES_FIELD) != sequence and field in (FRAMES_FIELD, "source_pose"):
            raise ApiError(404, f"a {record.kind} job has no {field} input (its links.inputs lists those it has)",
                           field=field)
        name = f"views/{field}.glb"
        path = self.storage.file(job_id, name)
        if path is None:
            try:
                with self.storage.inputs_folder(job_id) as folder:
                    examples, limits = self.settings.examples_dir, self.settings.input_limits
                    data = (source_frames_glb(folder, record, examples, limits) if field == FRAMES_FIELD
                            else input_mesh_glb(folder, record, examples, field, limits))
            except InputError as exc:  # the example was removed since the job ran
                raise ApiError(404, exc.reason, field=field) from None
            self.storage.write_file(job_id, name, data)
            path = self.storage.file(job_id, name)
        return path
