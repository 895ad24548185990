"""The durable records the job store writes: job.json (JobRecord), the progress a running job writes to its
RQ job.meta (ProgressMeta), and the names they use.

The API and the worker both read and write them; the API's own request and response models are
service/schemas.py.
"""
from datetime import datetime
from typing import Literal

from pydantic import BaseModel, Field

JobStatusName = Literal["queued", "running", "retrying", "finished", "failed", "cancelled"]
JobKind = Literal["pose", "sequence"]
TERMINAL: frozenset[str] = frozenset({"finished", "failed", "cancelled"})
MESH_FIELDS = ("source_rest", "source_pose", "target_rest")
RESULT_FORMATS = ("glb", "obj", "ply", "usdc")


class ProgressMeta(BaseModel):
    """What a running job writes to its RQ job.meta, at most every progress_interval_s."""
    attempt: int = 1
    phase: Literal["loading", "fitting", "solving", "writing", "measuring"] = "loading"
    iteration: int = 0
    max_iterations: int = 0
    elapsed_s: float = 0.0
    energies: dict[str, float] = Field(default_factory=dict)


class JobRecord(BaseModel):
    """The durable record of one job: ``job.json`` in its storage folder.

    Written atomically by the API (queued, cancelled; failed when RQ failed
    it or lost it), the worker (running, finished, failed, retrying after a
    killed work horse) and the failure callback (abandoned: retrying or
    failed), always through ``advanced``. It is what answers once Redis has
    forgotten the job.
    """
    id: str
    owner: str | None = Field(None, description="Hash of the API key that submitted the job, None without auth.")
    created_at: datetime
    status: JobStatusName = "queued"
    example: str | None = None
    files: dict[str, str] = Field(default_factory=dict, description="Form field -> file name in inputs/.")
    uploaded_names: dict[str, str] = Field(default_factory=dict, description="Form field -> client's file name.")
    options: dict = Field(default_factory=dict, description="Validated solver options (full TransferOptions dump).")
    attempts: int = 0
    max_attempts: int | None = Field(None, description="Attempts a lost worker allows (retries + 1, set at submit).")
    worker: str | None = Field(None, description="Name of the RQ worker of the latest attempt.")
    started_at: datetime | None = None
    finished_at: datetime | None = None
    iterations: int | None = None
    converged: bool | None = None
    error: str | None = None
    kind: JobKind = Field("pose", description="One pose, or a pose sequence (source_frames).")
    sequence: dict | None = Field(None, description="Sequence jobs: frames, fps, ground, sequence options, chunks.")
    from_job: str | None = Field(None, description="The finished job whose inputs this one reuses (copied into its "
                                                   "inputs/) and whose result it starts from (POST from_job).")

    def advanced(self, **changes) -> "JobRecord":
        """This record with ``changes``, or this record itself when they would move it backwards: a terminal
        status (finished, failed, cancelled) is final, whoever writes next (a late worker, a retry, a failure
        callback), and no status returns to ``queued`` once a worker took the job (a retry is ``retrying``)."""
        new = changes.get("status", self.status)
        if self.status in TERMINAL or (new == "queued" and self.status != "queued"):
            return self
        return self.model_copy(update=changes)
