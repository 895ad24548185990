"""A corpus of mesh pathologies (issue 31) through `shape-transfer run` and POST /v1/jobs: faces repeating a
vertex, a duplicate face, a non-manifold edge, NaN, inf, huge and tiny coordinates, an isolated vertex,
zero-area parts and faces, a part with no faces, an empty file and files cut short, each made from a bundled
case (all have the same 13,718-vertex body).

Each ends in a refusal that names the file (the API: the form field), the vertex or face and the reason (exit 2
with one line; a 4xx JSON error), or in a result (exit 0; a job that finishes), within its time limit, and never
in a crash: a repeated index, two corners of a face at one point and a mesh 1e-200 across each made the part
tree's nested dissection (METIS) abort (``free(): invalid size``); the readers read a PLY, OFF or OBJ cut short
as the faces it still had.
"""
import json
import re
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from time import perf_counter

import numpy as np
import pytest
import trimesh

from service_helpers import EXAMPLE, wait_status
from solver.errors import InputError
from solver.io.meshes import mesh_bytes, read_mesh
from solver_cases import case

CLI_S = 10.0     # the limit for an answer on the command line, a solve's included
ANSWER_S = 5.0   # the API's refusal: validation runs before anything is queued
JOB_S = 10.0     # a job's own run, from its record's started_at to its finished_at
MESHES = ("source_rest", "source_pose", "target_rest")
OPTIONS = {"max_iterations": 1}


class Base:
    """The case's files {field: (file name, bytes)} and the edits that make a pathology of them."""

    def __init__(self, name: str):
        c = case(name)
        self.V, self.F, self.seg = c.meshes, c.faces, c.segmentation

    def files(self) -> dict[str, tuple[str, bytes]]:
        return {**{f: (f"{f}.ply", mesh_bytes(self.V[f], self.F, "ply")) for f in MESHES},
                "segmentation": ("segmentation.json", json.dumps(self.seg).encode())}

    def every(self, edit: Callable) -> dict:
        """Each mesh as ``edit(V, F)`` gives it (copies), so that the three still share one template."""
        return {f: (f"{f}.ply", mesh_bytes(*edit(self.V[f].copy(), self.F.copy()), "ply")) for f in MESHES}

    def vertex(self, field: str, v: int, axis: int, value: float, ext: str = "ply") -> dict:
        V = self.V[field].copy()
        V[v, axis] = value
        return {field: (f"{field}.{ext}", mesh_bytes(V, self.F, ext))}

    def cut(self, field: str, ext: str, fraction: float) -> dict:
        data = mesh_bytes(self.V[field], self.F, ext)
        return {field: (f"{field}.{ext}", data[:int(len(data) * fraction)])}

    def segmentation(self, **changes) -> dict:
        return {"segmentation": ("segmentation.json", json.dumps({**self.seg, **changes}).encode())}

    def with_one_more_vertex(self, edit: Callable) -> dict:
        """``every(edit)`` for an edit that appends a vertex, labelled with the part of vertex 0."""
        return {**self.every(edit), **self.segmentation(labels=[*self.seg["labels"], self.seg["labels"][0]])}

    def part_vertices(self, part: str) -> np.ndarray:
        return np.flatnonzero(np.asarray(self.seg["labels"]) == self.seg["parts"].index(part))

    def speck(self, inside: str) -> dict:
        """A part 'speck' of one vertex amid part ``inside``, its child: every face it touches is ``inside``'s."""
        labels = list(self.seg["labels"])
        labels[int(self.part_vertices(inside)[500])] = len(self.seg["parts"])
        return self.segmentation(parts=[*self.seg["parts"], "speck"], labels=labels,
                                 parents={**self.seg["parents"], "speck": inside})


def repeat_corner(count: int) -> Callable:
    def edit(V, F):
        F[:count, 1] = F[:count, 0]
        return V, F
    return edit


def duplicate_face(V, F):
    return V, np.vstack([F, F[:1]])


def non_manifold_edge(V, F):
    """A third face on the edge of face 0's first two corners, to a new vertex 1 cm off it."""
    a, b = F[0, :2]
    return np.vstack([V, (V[a] + V[b]) / 2 + [0.0, 0.0, 0.01]]), np.vstack([F, [[a, b, len(V)]]])


def isolated_vertex(V, F):
    return np.vstack([V, V[:1] + 0.001]), F


def collapse(vertices: np.ndarray) -> Callable:
    """Every vertex of ``vertices`` moved onto the first: the faces among them have zero area."""
    def edit(V, F):
        V[vertices] = V[vertices[0]]
        return V, F
    return edit


def collinear_face(V, F):
    """Face 100's corners on one line along x, at steps a float32 PLY holds exactly."""
    a, b, c = F[100]
    V[b], V[c] = V[a] + [2.0 ** -7, 0, 0], V[a] + [2.0 ** -6, 0, 0]
    return V, F


def scaled(factor: float) -> Callable:
    return lambda V, F: (V * factor, F)


def obj_exact(V, F) -> bytes:
    """An OBJ with every digit of the coordinates (trimesh's writes eight decimals: 1e-200 would be 0)."""
    return "".join([*(f"v {x!r} {y!r} {z!r}\n" for x, y, z in V.tolist()),
                    *(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F.tolist())]).encode()


@dataclass(frozen=True)
class Pathology:
    """One bad input: ``files(base)`` replaces some of the case's files; ``reason``, a pattern of the refusal's
    reason (None: a result); ``field``, the file it names."""
    name: str
    files: Callable[[Base], dict]
    reason: str | None = None
    field: str = "source_rest"
    cli_name: str | None = None  # what the command line names, where not the file


def _ring(base: Base) -> np.ndarray:
    """Vertex 5000 and its neighbours: collapsed, 12 faces of 27420 have zero area (under the 1% the
    degenerate-fraction check allows)."""
    return np.unique(base.F[np.any(base.F == 5000, axis=1)])


CORPUS = [
    Pathology("one face repeating a vertex", lambda b: b.every(repeat_corner(1)),
              r"face 0 repeats vertex \d+ \(\d+ \d+ \d+; 1 such faces\)"),
    Pathology("200 faces repeating a vertex", lambda b: b.every(repeat_corner(200)),
              r"face 0 repeats vertex \d+ \(\d+ \d+ \d+; 200 such faces\)"),
    Pathology("a duplicate face", lambda b: b.every(duplicate_face)),
    Pathology("a non-manifold edge", lambda b: b.with_one_more_vertex(non_manifold_edge)),
    Pathology("an isolated vertex", lambda b: b.with_one_more_vertex(isolated_vertex)),
    Pathology("a NaN coordinate", lambda b: b.vertex("source_pose", 11, 1, np.nan),
              r"vertex 11 has a non-finite coordinate: y = nan \(1 such vertex\)", "source_pose"),
    Pathology("an infinite coordinate", lambda b: b.vertex("source_pose", 11, 2, np.inf, "obj"),
              r"vertex 11 has a non-finite coordinate: z = inf \(1 such vertex\)", "source_pose"),
    Pathology("a vertex at 1e30", lambda b: b.vertex("source_pose", 11, 0, 1e30),
              r"vertex 11 lies at \(1e\+30, .*a stray vertex", "source_pose"),
    Pathology("a mesh at 1e30", lambda b: b.every(scaled(1e30)),
              r"vertex \d+ has coordinate [xyz] = [\d.]+e\+30, beyond ±1e\+30: scale the mesh down"),
    Pathology("a mesh at 1e-200", lambda b: {f: (f"{f}.obj", obj_exact(b.V[f] * 1e-200, b.F)) for f in MESHES},
              r"its vertices span [\d.]+e-200 along [xyz], their widest, under 1e-30: scale the mesh up"),
    Pathology("a zero-area part", lambda b: b.every(collapse(b.part_vertices("neck"))),
              r"face \d+ \(\d+ \d+ \d+\) has zero area: its corners \d+ and \d+ coincide at \(.+\) \(\d+ such "
              r"faces\)"),
    Pathology("zero-area faces around a vertex", lambda b: b.every(collapse(_ring(b))),
              r"face \d+ \(\d+ \d+ \d+\) has zero area: its corners \d+ and \d+ coincide at .* \(12 such faces\)"),
    Pathology("a face with collinear corners", lambda b: b.every(collinear_face),
              r"face 100 \(\d+ \d+ \d+\) has zero area: its corners lie on one line, \d+ at \(.*\) \(1 such faces\)"),
    # named by its field, not its file, on the command line: solver.segmentation.part_geometry checks it
    Pathology("a part with no faces", lambda b: b.speck("head"), r"part 'speck' owns no face", "segmentation",
              cli_name="segmentation"),
    Pathology("an empty file", lambda b: {"source_pose": ("source_pose.ply", b"")}, "file is empty", "source_pose"),
    Pathology("a PLY cut short", lambda b: b.cut("source_pose", "ply", 0.9),
              r"declares \d+ vertices and \d+ faces, more than its \d+ bytes can hold", "source_pose"),
    Pathology("an OBJ cut short", lambda b: b.cut("source_pose", "obj", 0.9),
              r"face \d+ \(line \d+\) has 1 corner, not 3 or more \(a file cut short\?\)", "source_pose"),
    Pathology("an OFF cut short", lambda b: b.cut("source_pose", "off", 0.9),
              r"declares \d+ vertices and \d+ faces, which take at least \d+ values, but holds \d+ "
              r"\(a file cut short\?\)", "source_pose"),
    Pathology("a GLB cut short", lambda b: b.cut("source_pose", "glb", 0.9),
              r"not a readable GLB file \(buffer 0 declares \d+ bytes but the file holds \d+\)", "source_pose"),
]
NAMES = [p.name for p in CORPUS]


@pytest.fixture(scope="module")
def corpus() -> dict[str, dict[str, tuple[str, bytes]]]:
    """{pathology: the case's files with the pathology's in place}."""
    base = Base(EXAMPLE)
    return {p.name: {**base.files(), **p.files(base)} for p in CORPUS}


# -- the readers on their own --------------------------------------------------------------------

def _file(V, F, kind: str) -> bytes:
    """The mesh as a ``kind`` file: a format's extension, or 'ascii.ply'."""
    if kind == "ascii.ply":
        return trimesh.Trimesh(V, F, process=False).export(file_type="ply", encoding="ascii")
    return mesh_bytes(V, F, kind)


@pytest.mark.parametrize("fraction", [0.5, 0.999])
@pytest.mark.parametrize("kind", ["ply", "ascii.ply", "obj", "off", "glb"])
def test_a_file_cut_short_is_refused_by_its_reader(kind, fraction):
    """Every format, cut in its vertices or in its last face: an ascii PLY or an OFF read the faces it still
    had, an OBJ dropped its cut face or read its vertices as one column."""
    c = case(EXAMPLE)
    data = _file(c.meshes["source_pose"], c.faces, kind)
    with pytest.raises(InputError) as refused:
        read_mesh(data[:int(len(data) * fraction)], f"pose.{kind.rsplit('.', 1)[-1]}")
    assert str(refused.value).startswith("pose.")


# -- the command line ----------------------------------------------------------------------------

def _run_cli(folder: Path, files: dict) -> tuple[subprocess.CompletedProcess, float]:
    """`shape-transfer run` on ``files`` written to ``folder``; its CompletedProcess and wall time."""
    folder.mkdir()
    for name, data in files.values():
        (folder / name).write_bytes(data)
    flags = [x for field, (name, _) in files.items() for x in (f"--{field.replace('_', '-')}", folder / name)]
    tic = perf_counter()
    done = subprocess.run([str(Path(sys.executable).parent / "shape-transfer"), "run", *flags, "--out",
                           folder / "result.ply", "--max-iters", str(OPTIONS["max_iterations"])],
                          capture_output=True, text=True, timeout=120)
    return done, perf_counter() - tic


def time_limit(clean_s: float, floor_s: float) -> float:
    """``floor_s`` (the issue's 10 s) wherever the unmodified case takes under half of it, twice the unmodified
    case's time where the machine is slower or loaded: a hang (METIS spun for an hour) fails either way."""
    return max(floor_s, 2 * clean_s)


@pytest.fixture(scope="module")
def cli_answers(corpus, tmp_path_factory) -> dict[str, tuple[subprocess.CompletedProcess, float, Path]]:
    """{pathology, and None for the unmodified case: (CompletedProcess, seconds, its folder)}, two runs at a
    time (a command line is a process of its own, each timed on its own)."""
    root = tmp_path_factory.mktemp("corpus")
    inputs = {None: Base(EXAMPLE).files(), **corpus}
    folders = {name: root / f"case{k}" for k, name in enumerate(inputs)}
    with ThreadPoolExecutor(2) as pool:
        runs = {name: pool.submit(_run_cli, folders[name], files) for name, files in inputs.items()}
        return {name: (*run.result(), folders[name]) for name, run in runs.items()}


@pytest.mark.parametrize("pathology", CORPUS, ids=NAMES)
def test_the_command_line_refuses_in_one_line_or_solves(pathology, corpus, cli_answers):
    done, seconds, folder = cli_answers[pathology.name]
    clean, clean_s, _ = cli_answers[None]
    assert clean.returncode == 0, clean.stderr
    assert seconds < time_limit(clean_s, CLI_S), f"{seconds:.1f} s, the unmodified case {clean_s:.1f} s"
    if pathology.reason is None:
        assert done.returncode == 0, done.stderr
        assert np.isfinite(read_mesh(folder / "result.ply")[0]).all()
        return
    assert done.returncode == 2 and done.stderr.count("\n") == 1, (done.returncode, done.stderr[-2000:])
    named = pathology.cli_name or corpus[pathology.name][pathology.field][0]
    assert re.search(f"^shape-transfer: error: {re.escape(named)}: {pathology.reason}", done.stderr), done.stderr
    assert not (folder / "result.ply").exists()


# -- the API -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def measured() -> dict:
    """What this module measured once, kept for its other tests (a module fixture cannot take one_worker)."""
    return {}


@pytest.fixture
def clean_job_s(client, one_worker, measured) -> float:
    """Run time of the unmodified case's job (its record's finished_at less started_at), once a module."""
    if "job" not in measured:
        measured["job"] = _job_seconds(client, _submitted(client, Base(EXAMPLE).files()))
    return measured["job"]


def _submitted(client, files: dict) -> str:
    r = client.post("/v1/jobs", files=files, data={"options": json.dumps(OPTIONS)})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _job_seconds(client, job_id: str) -> float:
    """Seconds job ``job_id`` ran, once it finished (a failure is a crash here: AssertionError)."""
    done = wait_status(client, job_id, {"finished", "failed", "cancelled"}, timeout=120)
    assert done["status"] == "finished", done
    return (datetime.fromisoformat(done["finished_at"]) - datetime.fromisoformat(done["started_at"])).total_seconds()


@pytest.mark.parametrize("pathology", CORPUS, ids=NAMES)
def test_the_api_refuses_naming_the_field_or_runs_the_job(pathology, corpus, client, one_worker, clean_job_s):
    tic = perf_counter()
    r = client.post("/v1/jobs", files=corpus[pathology.name], data={"options": json.dumps(OPTIONS)})
    answered = perf_counter() - tic
    if pathology.reason is None:
        assert r.status_code == 202, r.text
        seconds = _job_seconds(client, r.json()["id"])
        assert seconds < time_limit(clean_job_s, JOB_S), f"{seconds:.1f} s, the unmodified case {clean_job_s:.1f} s"
        return
    assert 400 <= r.status_code < 500 and answered < ANSWER_S, (r.status_code, answered, r.text)
    detail = r.json()["detail"]
    assert detail["field"] == pathology.field and re.match(pathology.reason, detail["reason"]), detail
    assert detail["code"] in ("invalid_input", "too_large"), detail
