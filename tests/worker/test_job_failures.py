"""A job's own failure ends in the same words whichever job it is: a sequence part that runs past job_timeout_s
fails its sequence with the timeout, named after the part, and RQ does not run it again.

The job functions run in this process on a real RQ SimpleWorker (its real timeout, SIGALRM), against a record
stored in the test deployment's storage, on a queue of their own.
"""
import time

import pytest
from rq import Queue, Retry, SimpleWorker


@pytest.fixture
def one_second_jobs(settings, monkeypatch):
    """The test deployment's settings with job_timeout_s 1, as the job functions here read them (get_settings)."""
    from jobstore.settings import get_settings
    monkeypatch.setenv("SHAPE_TRANSFER_JOB_TIMEOUT_S", "1")
    get_settings.cache_clear()
    yield get_settings()
    monkeypatch.undo()
    get_settings.cache_clear()


def stored_sequence(storage) -> str:
    """The id of a one-chunk sequence job stored queued, as the API leaves it."""
    from jobstore.records import JobRecord
    from jobstore.sequences import chunk_job_id
    from jobstore.storage import new_job_id, utcnow
    job_id = new_job_id()
    chunk = {"index": 0, "first": 0, "start": 0, "stop": 1, "rq_id": chunk_job_id(job_id, 0)}
    record = JobRecord(id=job_id, created_at=utcnow(), kind="sequence",
                       sequence={"frames": 1, "fps": 30.0, "chunks": [chunk]})
    storage.write_record(record, storage.staging_dir(job_id))
    storage.commit(job_id)
    return job_id


@pytest.mark.parametrize("function, args, rq_id, label", [
    ("worker.sequence_jobs.assemble", (), "{}", "assembly"),
    ("worker.sequence_jobs.run_chunk", (0,), "{}_chunk0", "chunk 0")])
def test_a_sequence_part_that_times_out_fails_the_job_with_the_timeout(one_second_jobs, monkeypatch, function, args,
                                                                        rq_id, label):
    import worker.sequence_jobs
    from jobstore.queue import JobQueue
    from jobstore.storage import Storage
    settings = one_second_jobs
    storage = Storage(settings.storage_dir)
    job_id = stored_sequence(storage)
    monkeypatch.setattr(worker.sequence_jobs, "sequence_inputs", lambda *_: time.sleep(10))  # past the timeout
    queue = Queue(f"{settings.queue_name}-timeouts", connection=JobQueue(settings).redis)
    job = queue.enqueue(function, job_id, *args, job_id=rq_id.format(job_id), job_timeout=settings.job_timeout_s,
                        retry=Retry(max=1))
    SimpleWorker([queue], connection=queue.connection).execute_job(job, queue)  # work() would wait on its pubsub
    record = storage.read_record(job_id)
    assert record.status == "failed" and record.error == f"{label} timed out after 1 s (job_timeout_s)", record.error
    assert job.get_status() == "failed"  # its own error: not retried (a retry would be queued again)
