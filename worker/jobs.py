"""The transfer job: a plain importable function RQ runs as ``worker.jobs.run_transfer(job_id)``.

It reads the job's inputs from the storage folder (and, for a from_job job,
the earlier job's result to start from), runs the solver with a
bounded-rate progress callback, and writes result.glb/.obj/.ply/.usdc, energy.json,
report.json, highlights.json (per-vertex flags for the studio's viewer) and
snapshots/<iteration>.glb (when options.snapshot_iterations asked for them)
atomically, then job.json last (its ``finished`` is the
commit point). It runs under worker.running.run_job_safely: errors of its
own are final, so RQ retries only a job whose worker died (see
record_abandoned). Its loading (under load_timeout_s), fit and solve run
watched (worker.running.watched), so a cancel stops any of them within
progress_interval_s, the stretches with no progress callback included.
"""
import numpy as np
from rq.exceptions import AbandonedJobError
from rq.job import Job

from jobstore.inputs import TEMPLATE_RESULT, iteration_cap, load_job_inputs, load_job_start
from jobstore.records import RESULT_FORMATS, JobRecord
from jobstore.sequences import sequence_part
from jobstore.settings import Settings, get_settings
from jobstore.storage import Storage, utcnow
from jobstore.backends import open_storage
from solver.io.meshes import mesh_bytes
from solver.evaluation.highlights import highlights
from solver.evaluation.metrics import measure, metric_setup
from solver.options import TransferOptions
from solver.registration.target import TargetFit, carried_ids, fit_target, output_mesh
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import TransferResult, transfer
from worker.progress import ProgressReporter
from worker.running import fail_record, fail_sequence, load_watched, open_job, run_job_safely, started, watched


def run_transfer(job_id: str) -> dict:
    """Run the transfer of stored job ``job_id``; returns a small summary (RQ keeps it as the job's result)."""
    opened = open_job(job_id)
    return run_job_safely(started(opened, opened.record.attempts + 1), "", solve_transfer, fail_record)


def solve_transfer(settings: Settings, storage: Storage, job: Job, record: JobRecord) -> dict:
    """The transfer of a started job (run_transfer): its inputs loaded, the target fitted if need be, the solve,
    its results written, then its record finished."""
    reporter = ProgressReporter(job, storage, record.id, settings.progress_interval_s, record.attempts)
    reporter.phase("loading", iteration_cap(record))
    inputs, start = load_watched(settings, lambda: stored_inputs(settings, storage, record), reporter.poll)
    options = TransferOptions(**record.options)
    # watched: a cancel also stops the solver's set-up (factorizations, METIS), which calls no progress callback
    inputs, target_fit, result = watched(lambda: solved(inputs, options, start, reporter, record), reporter.poll,
                                         settings.progress_interval_s)
    reporter.phase("writing")
    write_results(storage, record.id, inputs, result, options, record.from_job, target_fit)
    record = storage.update_record(record.id, status="finished", finished_at=utcnow(), iterations=result.iterations,
                                   converged=result.converged)
    return {"status": record.status, "iterations": result.iterations, "converged": result.converged}


def stored_inputs(settings: Settings, storage: Storage, record: JobRecord) -> tuple[TransferInputs, np.ndarray | None]:
    """(inputs, start) of the stored one-pose job: its inputs read and validated, and the result a re-solve
    starts from (None for a cold start)."""
    with storage.inputs_folder(record.id) as folder:
        inputs, _ = load_job_inputs(folder, record, settings.examples_dir, settings.input_limits)
        return inputs, load_job_start(folder, record, settings.input_limits)


def solved(inputs: TransferInputs, options: TransferOptions, start: np.ndarray | None, reporter: ProgressReporter,
           record: JobRecord) -> tuple[TransferInputs, TargetFit | None, TransferResult]:
    """(inputs on the fitted template, the fit, the solve's result) of a loaded job: the target fitted if it has
    a mesh of its own (phase ``fitting``), then the solve (phase ``solving`` from its set-up on)."""
    if inputs.other_topology:
        reporter.phase("fitting", iteration_cap(record))
    inputs, target_fit = fit_target(inputs, options, check=reporter.poll)  # a cancel stops the fit too
    reporter.phase("solving")
    return inputs, target_fit, transfer(inputs, options, progress=reporter, start=start)


def write_results(storage: Storage, job_id: str, inputs: TransferInputs, result: TransferResult,
                  options: TransferOptions, from_job: str | None = None, target_fit: TargetFit | None = None) -> None:
    """The result meshes (on the target's own mesh for a fitted target, ``target_fit``, with the template's
    result kept as TEMPLATE_RESULT for a re-solve), snapshots, the complete energy curves, the report (its
    contact groups included, ``from_job``: the job whose result it started from, and the fit error) and the
    highlights, each atomic."""
    V, F, visual = output_mesh(result.vertices, inputs, target_fit)
    for fmt in RESULT_FORMATS:
        storage.write_file(job_id, f"result.{fmt}", mesh_bytes(V, F, fmt, visual))
    if target_fit is not None:
        storage.write_file(job_id, TEMPLATE_RESULT, mesh_bytes(result.vertices, result.faces, "ply"))
    # GLB only: the studio page scrubs through them in its viewer (paper Fig. 5d)
    for iteration, vertices in sorted(result.snapshots.items()):
        V, F, visual = output_mesh(vertices, inputs, target_fit)
        storage.write_file(job_id, f"snapshots/{iteration}.glb", mesh_bytes(V, F, "glb", visual))
    n = len(result.energy["total"])
    storage.write_json(job_id, "energy.json", {"iterations": list(range(n)), "terms": result.energy,
                                               "complete": True})
    report = result.report()
    report.pop("energy")  # energy.json has it
    report["from_job"] = from_job
    report["final_energies"] = {term: values[-1] for term, values in result.energy.items()}
    # penetrations, contacts kept, shape and volume error against the target; one setup for both files
    setup = metric_setup(inputs, options)
    vertices = result.vertices.astype("float64")
    report["quality"] = measure(vertices, setup)
    report["ground"] = setup.ground  # height along the up axis, input units (None: no ground); a viewer's floor
    if target_fit is not None:  # the job's status shows the quality: the fit error with it
        report["quality"]["target_fit"] = target_fit.report()
    flags = highlights(vertices, setup)
    if target_fit is not None:  # the viewer shows the result on the target's own mesh
        flags = {key: carried_ids(ids, target_fit, inputs.faces) if isinstance(ids, list) else ids
                 for key, ids in flags.items()}
        flags["vertex_count"] = int(len(target_fit.where.face))
    storage.write_json(job_id, "highlights.json", flags)
    storage.write_json(job_id, "report.json", report)


def record_abandoned(job: Job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback: note in job.json that the job's worker died (retried or failed).

    RQ calls it from whichever process runs StartedJobRegistry.cleanup (a
    worker's maintenance pass or the API) for a job whose heartbeat expired,
    before it retries or fails the job. Other failures are recorded by the
    job function itself, a killed work horse by the worker
    (worker.rq_worker.TransferWorker.handle_job_failure).
    """
    if exc_type is None or not issubclass(exc_type, AbandonedJobError):
        return
    record_failed_attempt(job, "the worker running it stopped responding (killed or lost)",
                          retried=bool(job.retries_left and job.retries_left > 0))


def record_failed_attempt(job: Job, cause: str, retried: bool) -> None:
    """job.json after RQ failed an attempt of RQ job ``job`` for ``cause`` (its worker or its work horse died):
    ``retrying`` (attempt n of m) when RQ runs it again, else ``failed``. A part of a sequence job (the fit, a
    chunk, the smoothing, a finish job: jobstore.sequences.sequence_part) fails it once out of retries (a
    retried one leaves it running)."""
    storage = open_storage(get_settings())
    job_id, part = sequence_part(job.id)
    record = storage.read_record(job_id)
    if record is None:
        return
    attempt = f"attempt {record.attempts}" + (f" of {record.max_attempts}" if record.max_attempts else "")
    if part:
        if not retried:  # the stages after it would wait for ever
            fail_sequence(storage, job.connection, record, f"{job.id}: {cause}; no retries left")
    elif retried:
        storage.update_record(job_id, status="retrying", error=f"{attempt} stopped: {cause}; retrying")
    else:
        fail_record(storage, job.connection, record, f"{attempt} stopped: {cause}; no retries left")
