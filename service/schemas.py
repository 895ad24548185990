"""The API's pydantic models: request forms and responses.

The routes and the OpenAPI document take their shapes from here; the durable
records the job store writes (JobRecord, ProgressMeta) are jobstore.records.
"""
from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from jobstore.records import JobKind, JobStatusName
from solver.options import ContactKind



class ErrorDetail(BaseModel):
    """What went wrong with a request; the same shape for every 4xx answer."""
    code: str = Field(description="Machine-readable kind: invalid_input, invalid_options, too_large, "
                                  "not_found, conflict, unauthorized, not_ready, busy, too_many_uploads, timeout, "
                                  "bad_request, method_not_allowed.")
    field: str | None = Field(None, description="The multipart field or option at fault (e.g. source_pose, "
                                                "options.max_iterations), if one is.")
    file: str | None = Field(None, description="The uploaded file name of that field, if it is a file.")
    reason: str = Field(description="Human-readable reason.")


class ErrorResponse(BaseModel):
    detail: ErrorDetail


class JobSubmitForm(BaseModel):
    """multipart/form-data body of POST /v1/jobs: four files, or `example`, plus optional options."""
    source_rest: bytes | None = Field(None, json_schema_extra={"format": "binary"},
                                      description="Source character in its rest pose (OBJ, PLY, OFF, glTF, GLB).")
    source_pose: bytes | None = Field(None, json_schema_extra={"format": "binary"},
                                      description="Source character in the pose to retarget, same template.")
    target_rest: bytes | None = Field(None, json_schema_extra={"format": "binary"},
                                      description="Target character in its rest pose, same template.")
    segmentation: bytes | None = Field(None, json_schema_extra={"format": "binary"},
                                       description="Segmentation JSON: parts, labels (one per vertex), parents, root.")
    example: str | None = Field(None, description="Name of a bundled example instead of files (GET /v1/examples): "
                                                  "a case, or a pose sequence (GET /v1/examples?kind=sequence; "
                                                  "a sequence job, `sequence` options apply).")
    options: str | None = Field(None, description='JSON object of solver options, e.g. {"preset": "paper", '
                                                  '"max_iterations": 200, "up": "y", "ground": "auto"}.')
    source_frames: bytes | None = Field(None, json_schema_extra={"format": "binary"}, description=(
        "A pose sequence instead of source_pose (an animation job): .zip of per-frame meshes (natural name "
        "order), .npz with a `frames` array (frames, vertices, 3), or .glb/.gltf whose mesh animates morph "
        "targets. The result is an animated GLB (result.glb), result.npz and result.zip."))
    source_animated: bytes | None = Field(None, json_schema_extra={"format": "binary"}, description=(
        "A skinned, animated .glb/.gltf instead of source_rest and source_frames (a sequence job): its bind pose "
        "is the source's rest, its first animation evaluated by linear blend skinning the frames (at its "
        "keyframes, or at `sequence` fps), its skin weights the segmentation unless `segmentation` or "
        "`joint_parts` is given. Refused (422) without a skin, weights, keyframes or with joints outside the "
        "node hierarchy."))
    joint_parts: bytes | None = Field(None, json_schema_extra={"format": "binary"}, description=(
        "With source_animated: JSON {joint name: part name} grouping the skin's joints into parts (a joint it "
        "does not name takes its nearest named ancestor's part)."))
    sequence: str | None = Field(None, description='JSON object of sequence options (with source_frames or a '
                                                   'sequence example), e.g. '
                                                   '{"fps": 30, "cutoff_hz": 6, "filter": true, "chunk_frames": 16}.')
    from_job: str | None = Field(None, description=(
        "Id of a finished one-pose job to re-solve instead of files or an example: the new job reuses its inputs "
        "and starts warm from its result; `options` apply over that job's options (a `preset` among them starts "
        "from that preset, keeping the earlier up and ground), e.g. "
        '{"contacts": {"drop": ["belly~forearm_l"]}}.'))


class Progress(BaseModel):
    phase: str = Field(description="loading, fitting (the template to a target of another topology), solving or writing.")
    iteration: int
    max_iterations: int
    fraction: float = Field(description="iteration / max_iterations (the solver may converge earlier).")
    elapsed_s: float
    eta_s: float | None = Field(description="Time left if every remaining iteration runs: an upper bound.")
    frames_done: int | None = Field(None, description="Sequence jobs: the clip's frames solved so far, each once "
                                                      "(a chunk's warm-up overlap not counted; then iteration "
                                                      "counts frames too).")
    frames: int | None = Field(None, description="Sequence jobs: the clip's frames.")
    parts_done: int | None = Field(None, description="Sequence jobs once every frame is solved (phases writing and "
                                                     "measuring): the finishing parts done, of `parts`.")
    parts: int | None = Field(None, description="Sequence jobs once every frame is solved: the finishing parts, "
                                                "the smoothing, one finish per chunk and the assembly.")


class JobLinks(BaseModel):
    self: str
    events: str
    energy: str
    result_glb: str
    result_obj: str | None = Field(None, description="One-pose jobs only.")
    result_ply: str | None = Field(None, description="One-pose jobs only.")
    result_npz: str | None = Field(None, description="Sequence jobs: frames (F, n, 3), faces, fps.")
    result_zip: str | None = Field(None, description="Sequence jobs: one PLY per frame.")
    result_usdc: str | None = Field(None, description="USD (usd-core's crate format): the mesh; for a sequence job "
                                                      "its points time-sampled at the sequence's frame rate.")
    highlights: str
    report: str = Field(description="The quality report (report.json) of the finished job.")
    snapshots: str
    contacts: str | None = Field(None, description="One-pose jobs: the source pose's contact groups.")
    inputs: dict[str, str] = Field(description="Input meshes as GLB, by field: source_rest, source_pose (one-pose "
                                                "jobs) or source_frames (sequence jobs: an animated GLB), target_rest, and for a "
                                                "bundled case its naive transfer, target_pose_naive.")


class ContactGroupSummary(BaseModel):
    """One contact group of the source pose (solver.terms.contact_groups): a connected patch of one kind of contact
    between two parts, or a part and the ground."""
    id: str = Field(description='"<part>~<part>:<k>" (part names sorted, ground last; k: that pair\'s groups, the '
                                'largest first): what options.contacts.drop and .keep name, as does "<part>~<part>" '
                                'for all the groups of a pair.')
    parts: list[str] = Field(description="The two part names; the second is `ground` for a ground group.")
    kind: ContactKind = Field(description="pose: made by the pose; morphology: already within t in source_rest "
                                          "(the body's own shape; not held unless options.morphology_contacts is "
                                          "keep); ground: a part on the ground.")
    held: bool = Field(description="Whether the solve holds it (with the job's options).")
    vertices: int = Field(description="Contact vertices in the group.")
    centroid: list[float] = Field(description="Mean position of those vertices on source_pose, input units.")
    kept_fraction: float | None = Field(None, description="Finished jobs: share of the group's contacts within 2t "
                                                          "in the result.")
    vertex_ids: list[int] | None = Field(None, description="GET /contacts?vertices=true: the group's distinct contact "
                                                           "vertices (indices, the vertex order of every mesh of the "
                                                           "job), for a viewer to highlight it.")


class ContactGroups(BaseModel):
    """GET /v1/jobs/{id}/contacts: the source pose's contact groups with what the job's options hold."""
    id: str = Field(description="The job.")
    measured: bool = Field(description="true: from the finished result (kept_fraction set); false: as listed when "
                                       "the job was submitted, before any solve.")
    groups: list[ContactGroupSummary]


class JobStatus(BaseModel):
    """GET /v1/jobs/{id}: where a job stands. ``finished``, ``failed`` and ``cancelled`` are final: once one is
    answered, every later answer says the same."""
    id: str
    status: JobStatusName = Field(description="queued, running, retrying (its worker or work horse died, the next "
                                              "attempt waits for a worker), finished, failed, cancelled.")
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    example: str | None = None
    uploaded_names: dict[str, str] = Field(default_factory=dict, description="Uploaded jobs: form field -> the "
                                                                             "file's name as the client sent it.")
    attempts: int = Field(0, description="Runs started so far (more than 1 after a worker died and it was retried).")
    max_attempts: int | None = Field(None, description="Runs a job may take when its worker dies (retries + 1): "
                                                       "`retrying` is attempt `attempts` of these lost, the next "
                                                       "one waiting for a worker.")
    worker: str | None = Field(None, description="Name of the worker that ran (or runs) the latest attempt.")
    queue_position: int | None = Field(None, description="Jobs ahead of this one in the queue (0 = next); queued only.")
    progress: Progress | None = None
    energies: dict[str, float] | None = Field(None, description="Latest energy per term (shape, volume, repulsion, "
                                                                "attraction, total).")
    error: str | None = Field(None, description="Why a failed job failed.")
    cancel_requested: bool = False
    iterations: int | None = None
    converged: bool | None = None
    quality: dict | None = Field(None, description="Quality report of the result (finished jobs); for a target "
                                                   "of another topology than the source's, target_fit: the fit "
                                                   "error of the template (mean, max, fraction_beyond_threshold, "
                                                   "input units; largest_turn_deg, turned_part: its part turned "
                                                   "most from the source's rest pose; seam_split: true for the "
                                                   "template's own mesh split along UV seams, solved without "
                                                   "a fit); for a sequence on the target's own skeleton, rig: "
                                                   "joints keyed, corrective shapes and the vertices they move, "
                                                   "the skinned and the delivered distance to the solved frames "
                                                   "(mean and max, mm), the fit's time per frame.")
    options: dict = Field(default_factory=dict)
    links: JobLinks
    kind: JobKind = "pose"
    frames: int | None = Field(None, description="Sequence jobs: frames in the sequence.")
    fps: float | None = Field(None, description="Sequence jobs: frame rate of the result's animation.")
    source_read: dict | None = Field(None, description=(
        "Sequence jobs of a skinned source (source_animated): what was read of its file (character, meshes, "
        "vertices, seam_copies_welded, pieces, joints, parts_from, animation, animations) and its warnings "
        "(an animation that barely moves)."))
    from_job: str | None = Field(None, description="The job this one re-solves from (POST from_job).")
    ground: float | None = Field(None, description="The ground height the solver used, along the up axis in input "
                                                   "units (null: no ground): sequence jobs from the submit on, "
                                                   "one-pose jobs once finished.")
    contact_groups: list[ContactGroupSummary] | None = Field(
        None, description="Finished one-pose jobs: the source pose's contact groups, whether each was held and "
                          "the fraction kept in the result (also GET /v1/jobs/{id}/contacts).")


class JobList(BaseModel):
    jobs: list[JobStatus]
    total: int
    limit: int
    offset: int
    next: str | None = Field(None, description="URL of the next page, if any.")


class EnergyCurves(BaseModel):
    """Energy per term per iteration; partial (complete=false) while the job runs."""
    iterations: list[int]
    terms: dict[str, list[float]]
    complete: bool


class QualityReport(BaseModel):
    """A finished job's report.json as the worker wrote it: the fields below, and more by kind (a one-pose job's
    `iterations`, `converged`, `contacts`, `contact_groups`, `penetrations`, `final_energies`, `from_job`; a
    sequence job's `frames`, `fps`, `chunks`, `stages`, `per_frame`, `rig`)."""
    model_config = ConfigDict(extra="allow")
    quality: dict = Field(description="The quality measures (`solver.evaluation.metrics`; a sequence job's "
                                      "`summary`, `per_frame`, `contact_frames` and `temporal`), as the status's "
                                      "`quality`.")
    seconds: float = Field(description="Wall seconds of the solve (a sequence job: of all its parts).")
    options: dict = Field(description="The solver options the job ran with.")
    ground: float | None = Field(None, description="The ground height along the up axis, input units; null: none.")


class Highlights(BaseModel):
    """Vertex index lists of a finished job's result, for colouring it (the studio's viewer)."""
    vertex_count: int
    penetrating: list[int] = Field(description="Vertices inside a part they must not enter (the quality report's "
                                               "penetrations).")
    below_ground: list[int] = Field(description="Vertices under the ground.")
    contacts_kept: list[int] = Field(description="Vertices of source_pose's contacts (pairs and ground) kept in the "
                                                 "result (within 2t).")
    contacts_lost: list[int] = Field(description="Vertices of source_pose's contacts the result lost.")


class SnapshotList(BaseModel):
    """Iterations whose vertices a finished job kept (options.snapshot_iterations), each fetchable as GLB."""
    iterations: list[int]
    links: dict[str, str] = Field(description="Iteration -> URL of its GLB.")


class ExampleCase(BaseModel):
    """A bundled example: a case (kind pose, examples/<name>/) or a pose sequence (examples/sequences/<name>/).
    Either is submitted by name, ``example=<name>``; a sequence example makes a sequence job."""
    name: str
    kind: JobKind = Field("pose", description="pose: one transfer; sequence: a pose sequence (a sequence job).")
    description: str = ""
    up: str | None = None
    ground: str | float | None = None
    frames: int | None = Field(None, description="Sequence examples: frames in the sequence.")
    fps: float | None = Field(None, description="Sequence examples: its frame rate.")
    preview: str | None = Field(None, description="URL of the example's preview picture (PNG), if it has one.")


class ExampleList(BaseModel):
    examples: list[ExampleCase]


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Readiness(BaseModel):
    """GET /readyz: whether jobs can be submitted and run now, and if not, why."""
    ready: bool = Field(description="Redis and the job store answer, and a worker is alive.")
    redis: bool
    storage: bool = Field(description="The job store answers: always with storage=local; with storage=s3 a HEAD of "
                                      "the bucket within about 2 s (checked at most once a second).")
    workers: int = Field(description="Workers on the queue with a recent heartbeat.")
    reason: str | None = Field(None, description="Why not ready: each failing check's reason, joined by '; '.")
