"""Service and worker settings, read from the environment (prefix ``SHAPE_TRANSFER_``).

The API and the worker read the same settings, so one environment (or one
``.env`` file) configures a whole deployment. Every field's description is
its documentation; docs/service.md's settings table repeats them (a test
checks that it lists every setting).
"""
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from solver.limits import DEFAULT_LIMITS, InputLimits

MiB = 1024 * 1024


class Settings(BaseSettings):
    """Everything an operator can set; defaults suit one machine on loopback."""

    model_config = SettingsConfigDict(env_prefix="SHAPE_TRANSFER_", env_file=".env", extra="ignore")

    redis_url: str = Field("redis://127.0.0.1:6379/0", description="Redis holding the queue, job state and progress.")
    queue_name: str = Field("shape-transfer", description="RQ queue the API enqueues on and the workers listen to.")
    storage: Literal["local", "s3"] = Field("local", description=(
        "Where job inputs and results live: `local`, the folder storage_dir (a shared volume when API and "
        "workers run on different machines); `s3`, the bucket s3_bucket of an S3-compatible object store "
        "(then machines share no file system). Finished results live there, not only in Redis."))
    storage_dir: Path = Field(Path("var/storage"), description=(
        "Folder of job inputs and results with storage=local. With storage=s3, only this machine's own "
        "files: uploads being validated (incoming/) and inputs downloaded for a solve (scratch/)."))
    s3_endpoint_url: str | None = Field(None, description=(
        "URL of the S3 API (`http://seaweedfs:8333`, `http://minio:9000`); unset: AWS S3 of s3_region."))
    s3_bucket: str = Field("shape-transfer", description=(
        "Bucket of the jobs with storage=s3; an API creates it at its start if it does not exist."))
    s3_prefix: str = Field("", description=(
        "Key prefix of this deployment's objects in the bucket (`prod/`), so deployments can share one."))
    s3_region: str = Field("us-east-1", description="Region name the S3 requests are signed for.")
    s3_access_key_id: str | None = Field(None, description=(
        "Access key of the object store; unset: boto3's own chain (AWS_ACCESS_KEY_ID, ~/.aws, instance role)."))
    s3_secret_access_key: SecretStr | None = Field(None, description="Secret key paired with s3_access_key_id.")
    storage_retry_s: float = Field(300, ge=0, description=(
        "How long a worker waits out an outage of the object store (storage=s3), retrying a read, a result "
        "write or a record update with backoff, before the job fails; the API never waits (503 not_ready)."))
    examples_dir: Path = Field(Path("examples"), description="Folder of bundled examples (`example=` submissions): cases in <name>/, pose sequences in sequences/<name>/.")
    max_upload_bytes: int = Field(64 * MiB, gt=0, description="Largest accepted size of one uploaded file, enforced while streaming.")
    max_request_bytes: int = Field(200 * MiB, gt=0, description="Largest accepted multipart request body, enforced while streaming.")
    max_form_field_bytes: int = Field(64 * 1024, gt=0, description="Largest accepted text form field (`options`, `example`).")
    max_segmentation_bytes: int = Field(8 * MiB, gt=0, description=(
        "Largest accepted segmentation JSON upload, enforced while streaming (413 naming "
        "`max_segmentation_bytes`): per-vertex part names of a 300,000-vertex mesh take about 4 MB, and JSON "
        "expands about ten times when parsed."))
    max_vertices: int = Field(DEFAULT_LIMITS.max_vertices, gt=0, description=(
        "Most vertices of one uploaded mesh or frame, checked against what the file declares before it is read "
        "(413 naming `max_vertices`)."))
    max_faces: int = Field(DEFAULT_LIMITS.max_faces, gt=0, description=(
        "Most triangles of one uploaded mesh, checked against what the file declares before it is read "
        "(413 naming `max_faces`)."))
    max_frames: int = Field(DEFAULT_LIMITS.max_frames, gt=0, description=(
        "Most frames of a sequence (zip members, .npz frames, glTF morph targets or keyframes), checked before "
        "they are decoded (413 naming `max_frames`)."))
    max_decompressed_bytes: int = Field(DEFAULT_LIMITS.max_decompressed_bytes, gt=0, description=(
        "Most bytes a zip's members or an .npz's arrays declare in all, and the most the decoded frames "
        "(float64) may take; checked from the headers before decompressing (413 naming "
        "`max_decompressed_bytes`). One zip member is held to max_upload_bytes, like an uploaded mesh."))
    upload_idle_timeout_s: float = Field(30.0, gt=0, description=(
        "An upload (POST /v1/jobs) whose body sends no byte for this long is answered 408 `timeout` with "
        "`Connection: close` and its staging folder removed, so a stalled client holds neither past it."))
    max_uploads_per_client: int = Field(8, ge=1, description=(
        "Most uploads (POST /v1/jobs, from its headers to its answer) one client has in flight in one API "
        "process: per API key where keys are set, else per client address (as uvicorn gives it: the proxy's "
        "X-Forwarded-For with --proxy-headers). Past it 429 `too_many_uploads`, with Retry-After."))
    max_uploads: int = Field(64, ge=1, description=(
        "Most uploads in flight in one API process, all clients together. Past it 503 `busy`, with "
        "Retry-After."))
    job_timeout_s: int = Field(3600, gt=0, description="A job running longer than this is killed and failed (RQ job timeout).")
    load_timeout_s: float = Field(300.0, gt=0, description=(
        "A job still loading its inputs (fetching, reading and validating them) after this long fails with "
        "'loading took longer than N s (load_timeout_s)'; a cancel stops the loading too."))
    result_ttl_s: int = Field(7 * 86400, gt=0, description=(
        "How long Redis keeps a finished job's RQ record; the results stay in storage_dir after it expires."))
    failure_ttl_s: int = Field(7 * 86400, gt=0, description="How long Redis keeps a failed job's RQ record and traceback.")
    retention_hours: float = Field(168.0, ge=0, description=(
        "Finished, failed and cancelled jobs are removed (files, record, list entry) this many hours after "
        "they ended, by the API's retention sweep; 0 keeps them for ever. Queued and running jobs are never "
        "removed."))
    retention_sweep_interval_s: float = Field(600.0, gt=0, description=(
        "Seconds between two retention sweeps of an API process (the first runs at its start)."))
    retries: int = Field(1, ge=0, description=(
        "How many times a job whose worker died (SIGKILL, lost machine) is re-run before it is failed. "
        "Errors raised by the solver itself are never retried."))
    api_keys: Annotated[list[str], NoDecode] = Field(default_factory=list, description=(
        "Accepted API keys, comma-separated. Empty: no authentication (then bind to loopback only). "
        "With keys, every /v1 request needs one (X-API-Key or Authorization: Bearer) and a key sees only its own jobs."))
    host: str = Field("127.0.0.1", description="Address `make up` binds the API to.")
    port: int = Field(8000, gt=0, lt=65536, description="Port `make up` binds the API to.")
    progress_interval_s: float = Field(0.5, gt=0, description=(
        "Least time between two progress writes to Redis by a running job; also how often it checks for a cancel."))
    events_poll_interval_s: float = Field(0.5, gt=0, description="How often an /events stream reads the job's progress from Redis.")
    worker_maintenance_interval_s: int = Field(5, ge=1, description=(
        "Seconds between a worker's maintenance passes (abandoned-job detection, registry cleanup); RQ's "
        "default is 600."))
    worker_heartbeat_interval_s: int = Field(2, ge=1, description=(
        "Seconds between a worker's heartbeats, idle or busy (RQ's job monitoring interval). /readyz counts a "
        "worker alive for two of them plus half a second, so it notices a dead worker within that (4.5 s)."))
    worker_redis_retry_s: float = Field(60, ge=0, description=(
        "How long each Redis command of a worker retries through an outage (a Redis restart) before it gives "
        "up; past it the worker waits for Redis and starts its work loop again, never exits."))
    worker_heartbeat_grace_s: int = Field(10, ge=1, description=(
        "A running job whose worker has not sent a heartbeat for this long (plus one heartbeat interval) is "
        "abandoned: it is retried or failed. RQ's built-in grace is 60 s."))
    jobs_page_max: int = Field(100, ge=1, description="Largest page size of GET /v1/jobs.")
    static_dir: Path | None = Field(None, description=(
        "Folder served at / (the studio web page); unset: service/static if it exists, else nothing."))
    three_dir: Path | None = Field(None, description=(
        "Folder of the `three` npm package (three.js, its GLTFLoader), served at /vendor/three for the studio "
        "page's 3D viewer; unset: node_modules/three of the project (after `npm ci`) if it exists."))
    loading_min_s: float = Field(0.0, ge=0, description=(
        "A test hook, 0 in a deployment: a job's loading lasts at least this long, its inputs read again and "
        "again until it has (real reading work, no sleep), so that tests can cancel a job while it loads and "
        "run one past load_timeout_s."))

    @field_validator("api_keys", mode="before")
    @classmethod
    def _split_keys(cls, value):
        if isinstance(value, str):
            return [k.strip() for k in value.split(",") if k.strip()]
        return value

    @model_validator(mode="after")
    def _s3_keys_paired(self):
        if (self.s3_access_key_id is None) != (self.s3_secret_access_key is None):
            raise ValueError("set both s3_access_key_id and s3_secret_access_key, or neither")
        return self

    @property
    def input_limits(self) -> InputLimits:
        """The solver readers' limits (solver.limits.InputLimits) of this deployment."""
        return InputLimits(max_vertices=self.max_vertices, max_faces=self.max_faces, max_frames=self.max_frames,
                           max_decompressed_bytes=self.max_decompressed_bytes,
                           max_member_bytes=self.max_upload_bytes)

    @property
    def jobs_dir(self) -> Path:
        return self.storage_dir / "jobs"


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings, read once from the environment."""
    return Settings()
