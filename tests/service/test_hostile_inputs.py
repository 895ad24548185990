"""Hostile inputs: decompression bombs, lying headers, huge declared counts, deep nesting, non-finite numbers,
sequence options past their caps. Every file is made here, in memory, a few hundred KB at most.

Through the real API each must answer 4xx with the usual error body within ANSWER_S while the API's memory
(its peak RSS, /proc/<pid>/status VmHWM after resetting it; the fixtures serve the API in a thread of this
test process, so <pid> is ours) grows by less than RSS_BUDGET; the readers refuse the same files on their own
(solver.limits.InputLimits) having allocated less than READ_BUDGET (tracemalloc's peak around the reader), and
the command line exits 2. Each budget is a few times what was measured and well under what a reader that
inflated the zip bomb's 100 MiB member, or allocated what a header declares, before refusing would take.
"""
import io
import json
import os
import re
import struct
import subprocess
import sys
import threading
import time
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from service_helpers import REPO, upload
from solver.errors import InputError
from solver.io.meshes import read_mesh
from solver.io.sequences import npz_bytes, read_sequence
from solver.limits import InputLimits, LimitError, loads_json
from solver.segmentation import load_segmentation
from solver.sequence.solve import SequenceOptions, chunk_plan

MiB = 1024 * 1024
# 14 MiB and 0.24 s measured at most (the zip bomb; the test process builds the uploads too): a 100 MiB buffer
# is mapped on its own (glibc's mmap threshold is at most 32 MiB), so it shows in the RSS even where freed memory
# is reused
RSS_BUDGET = 48 * MiB
ANSWER_S = 2.0
# a reader's peak allocation refusing a hostile file: 0.06 MiB measured (2 MiB for a glTF's, its imports' first)
READ_BUDGET = 4 * MiB
SEQUENCE_EXAMPLE = "walk_thin_to_big"


# -- hostile files ----------------------------------------------------------------------------

def zip_bomb(member_bytes: int = 100 * MiB, name: str = "f0.obj") -> bytes:
    """One member of ``member_bytes`` spaces, deflated to about a thousandth of that."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as archive:
        with archive.open(name, "w", force_zip64=True) as fh:
            chunk = b" " * MiB
            for _ in range(member_bytes // MiB):
                fh.write(chunk)
    return buf.getvalue()


def lying_zip(real_bytes: int = 8 * MiB, declared: int = 1000) -> bytes:
    """A zip whose member holds ``real_bytes`` of OBJ lines but whose headers say ``declared`` bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("f0.obj", b"v 0 0 0\n" * (real_bytes // 8))
    data = bytearray(buf.getvalue())
    local = data.find(b"PK\x03\x04")
    struct.pack_into("<I", data, local + 22, declared)
    central = data.find(b"PK\x01\x02")
    struct.pack_into("<I", data, central + 24, declared)
    return bytes(data)


def glb(doc: dict, blob: bytes = b"") -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text
    if blob:
        blob += b"\0" * (-len(blob) % 4)
        body += struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def huge_accessor_glb(count: int) -> bytes:
    """A few hundred bytes: a morph-target mesh whose POSITION accessor claims ``count`` vertices, no data."""
    return glb({"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
                "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "targets": [{"POSITION": 0}]}]}],
                "accessors": [{"componentType": 5126, "count": count, "type": "VEC3"}]})


def npz_declaring(shape: tuple, members: dict | None = None) -> bytes:
    """An .npz whose frames.npy header declares ``shape`` (float32) and holds no data."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as archive:
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False, "shape": shape})
        archive.writestr("frames.npy", header.getvalue())
        for key, value in (members or {}).items():
            archive.writestr(key, value)
    return buf.getvalue()


def many_frames_npz(frames: int = 1500, vertices: int = 4) -> bytes:
    return npz_bytes(np.zeros((frames, vertices, 3), np.float32), np.array([[0, 1, 2]]), 30.0)


def ply_declaring(vertices: int, faces: int = 1) -> bytes:
    return (f"ply\nformat binary_little_endian 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {faces}\nproperty list uchar int vertex_indices\nend_header\n"
            ).encode() + b"\0" * 64


def over_limit_obj(vertices: int) -> bytes:
    return b"v 0 0 0\n" * vertices + b"f 1 2 3\n"


def nested(depth: int) -> str:
    return "[" * depth + "]" * depth


# -- measuring the API process -----------------------------------------------------------------

def _status_kib(key: str, pid: int) -> int:
    return int(re.search(rf"^{key}:\s+(\d+) kB", Path(f"/proc/{pid}/status").read_text(), re.M).group(1))


class PeakRss:
    """Peak RSS growth of process ``pid`` over a block: VmHWM after resetting it (clear_refs 5), or, where
    that is refused, the highest VmRSS seen by a thread polling every 5 ms."""

    def __init__(self, pid: int):
        self.pid, self.growth = pid, 0

    def __enter__(self):
        self.base = _status_kib("VmRSS", self.pid) * 1024
        try:
            Path(f"/proc/{self.pid}/clear_refs").write_text("5")
            self.hwm = True
        except OSError:
            self.hwm = False
        self.peak, self._stop = self.base, threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()
        return self

    def _poll(self):
        while not self._stop.wait(0.005):
            self.peak = max(self.peak, _status_kib("VmRSS", self.pid) * 1024)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        peak = _status_kib("VmHWM", self.pid) * 1024 if self.hwm else self.peak
        self.growth = max(peak, self.peak) - self.base


# -- solver-level: the readers on their own -----------------------------------------------------

def refusal(read, data, *args, **kwargs) -> InputError:
    """The InputError ``read(data, *args, **kwargs)`` refuses ``data`` with, once its peak allocation meanwhile
    (tracemalloc: Python's and numpy's, the file made before) is under READ_BUDGET: a reader that inflated a
    member, or allocated what a header declares, before refusing would fail here."""
    tracemalloc.start()
    try:
        read(data, *args, **kwargs)
    except InputError as exc:
        peak = tracemalloc.get_traced_memory()[1]
        assert peak < READ_BUDGET, f"{read.__name__} allocated {peak / MiB:.1f} MiB before refusing: {exc}"
        return exc
    finally:
        tracemalloc.stop()
    raise AssertionError(f"{read.__name__} accepted it")


def test_zip_bomb_and_lying_zip_are_refused_before_decompressing():
    refused = refusal(read_sequence, zip_bomb(), "walk.zip")
    assert isinstance(refused, LimitError) and refused.limit == "max_member_bytes" and "f0.obj" in str(refused)
    tight = InputLimits(max_decompressed_bytes=2 * MiB, max_member_bytes=MiB)
    two = io.BytesIO()
    with zipfile.ZipFile(two, "w", zipfile.ZIP_DEFLATED) as archive:
        for k in range(3):
            archive.writestr(f"f{k}.obj", b" " * (MiB - 10))
    refused = refusal(read_sequence, two.getvalue(), "walk.zip", limits=tight)
    assert isinstance(refused, LimitError) and refused.limit == "max_decompressed_bytes"
    assert re.search("1000 bytes its header declares|CRC", str(refusal(read_sequence, lying_zip(), "walk.zip")))


def test_too_many_frames_is_refused_from_the_headers():
    assert "max_frames" in str(refusal(read_sequence, many_frames_npz(), "walk.npz"))
    refusal(read_sequence, npz_declaring((1500, 10 ** 6, 3)), "walk.npz")  # 7 GB declared, not held
    assert "max_frames" in str(refusal(read_sequence, many_frames_npz(61), "walk.npz",
                                       limits=InputLimits(max_frames=60)))
    assert read_sequence(many_frames_npz(60), "walk.npz", limits=InputLimits(max_frames=60)).frames.shape[0] == 60


@pytest.mark.parametrize("count", [2 * 10 ** 8, 10 ** 12])
def test_glb_accessor_counts_are_checked_before_allocating(count):
    assert isinstance(refusal(read_sequence, huge_accessor_glb(count), "walk.glb"), LimitError)
    assert isinstance(refusal(read_mesh, huge_accessor_glb(count), "target.glb"), LimitError)


def test_mesh_counts_are_checked_against_the_limits_and_the_file_size():
    assert "max_vertices" in str(refusal(read_mesh, ply_declaring(10 ** 9), "rest.ply"))
    assert "can hold" in str(refusal(read_mesh, ply_declaring(1000), "rest.ply"))  # within the limits, not in 64 B
    assert "max_vertices" in str(refusal(read_mesh, b"OFF\n1000000000 1 0\n0 0 0\n", "rest.off"))
    with pytest.raises(LimitError, match="max_vertices"):
        read_mesh(over_limit_obj(1001), "pose.obj", limits=InputLimits(max_vertices=1000))
    V, F = read_mesh(over_limit_obj(1000)[:-8] + b"f 1 2 3\n", "pose.obj", limits=InputLimits(max_vertices=1000))
    assert len(V) == 1000 and len(F) == 1


@pytest.mark.parametrize("label", ["10" + "0" * 30, "1e400", "1.5", "true", "-1"])
def test_segmentation_labels_that_overflow_or_are_not_indices(label):
    F = np.array([[0, 1, 2]])
    with pytest.raises(InputError, match="labels"):
        load_segmentation(f'{{"parts": ["a"], "labels": [0, 0, {label}]}}', 3, F)


def test_deep_nesting_and_non_finite_json_are_input_errors():
    F = np.array([[0, 1, 2]])
    with pytest.raises(InputError, match="nested too deeply"):
        load_segmentation(nested(200_000), 3, F)
    for text in ('{"ground": NaN}', '{"gamma_shape": Infinity}', '{"x": -Infinity}'):
        with pytest.raises(InputError, match="non-finite"):
            loads_json(text, "options")
    with pytest.raises(InputError):
        loads_json("1" * 5000, "options")


def test_sequence_option_caps():
    for values in ({"warm_max_iterations": 10 ** 9}, {"chunk_overlap": 10 ** 9, "chunk_frames": 1},
                   {"chunk_overlap": 5, "chunk_frames": 5}, {"cutoff_hz": float("inf")}):
        with pytest.raises(ValueError):
            SequenceOptions(**values)
    plan = chunk_plan(36, SequenceOptions(chunk_frames=4, chunk_overlap=3))
    assert sum(c.frames for c in plan) < 2 * 36


def test_cli_exits_2_with_one_line_for_an_over_limit_mesh(tmp_path):
    from solver.io.cases import load_case
    from solver.io.meshes import write_mesh
    case = load_case(REPO / "examples" / "step_contact_free")
    paths = {}
    for key in ("source_pose", "target_rest"):
        paths[key] = tmp_path / f"{key}.ply"
        write_mesh(paths[key], case.meshes[key], case.faces)
    paths["source_rest"] = tmp_path / "huge.ply"
    paths["source_rest"].write_bytes(ply_declaring(10 ** 9))
    (tmp_path / "seg.json").write_text(json.dumps(case.segmentation))
    done = subprocess.run([str(Path(sys.executable).parent / "shape-transfer"), "run",
                           "--source-rest", paths["source_rest"], "--source-pose", paths["source_pose"],
                           "--target-rest", paths["target_rest"], "--segmentation", tmp_path / "seg.json",
                           "--out", tmp_path / "out.ply"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "huge.ply" in done.stderr and "max_vertices" in done.stderr


# -- through the real API ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def sequence_uploads(case_files):
    files = upload({k: case_files[k] for k in ("source_rest", "target_rest", "segmentation")})
    return files


def _segmentation_with_label(case_files, text: str) -> bytes:
    seg = json.loads(case_files["segmentation"].read_text())
    labels = list(seg["labels"])
    labels[7] = "@@LABEL@@"
    seg["labels"] = labels
    return json.dumps(seg).replace('"@@LABEL@@"', text).encode()


def _cases(case_files):
    """(name, form files, form data, expected status, expected field) of every hostile submission."""
    pose = {k: case_files[k] for k in ("source_rest", "source_pose", "target_rest", "segmentation")}
    seq = {k: case_files[k] for k in ("source_rest", "target_rest", "segmentation")}
    opts = lambda text: {"options": text}  # noqa: E731
    return [
        ("zip bomb", upload(seq, {"source_frames": ("walk.zip", zip_bomb())}), {}, 413, "source_frames"),
        ("lying zip header", upload(seq, {"source_frames": ("walk.zip", lying_zip(2 * MiB))}), {}, 422,
         "source_frames"),
        ("glb accessor 2e8, no buffer view", upload(seq, {"source_frames": ("walk.glb", huge_accessor_glb(2 * 10 ** 8))}),
         {}, 413, "source_frames"),
        ("glb accessor 1e12", upload(seq, {"source_frames": ("walk.glb", huge_accessor_glb(10 ** 12))}), {}, 413,
         "source_frames"),
        ("glb target with a huge accessor", upload(pose, {"target_rest": ("target.glb", huge_accessor_glb(10 ** 12))}),
         {}, 413, "target_rest"),
        ("npz declaring a huge shape", upload(seq, {"source_frames": ("walk.npz", npz_declaring((1500, 10 ** 6, 3)))}),
         {}, 422, "source_frames"),
        ("1500 frames", upload(seq, {"source_frames": ("walk.npz", many_frames_npz())}), {}, 413, "source_frames"),
        ("ply declaring 1e9 vertices", upload(pose, {"source_rest": ("rest.ply", ply_declaring(10 ** 9))}), {}, 413,
         "source_rest"),
        ("obj over max_vertices", upload(pose, {"source_pose": ("pose.obj", over_limit_obj(300_001))}), {}, 413,
         "source_pose"),
        ("label 10**30", upload(pose, {"segmentation": ("seg.json", _segmentation_with_label(case_files, str(10 ** 30)))}),
         {}, 422, "segmentation"),
        ("label 1e400", upload(pose, {"segmentation": ("seg.json", _segmentation_with_label(case_files, "1e400"))}),
         {}, 422, "segmentation"),
        ("segmentation over max_segmentation_bytes",
         upload(pose, {"segmentation": ("seg.json", case_files["segmentation"].read_bytes() + b" " * MiB)}),
         {}, 413, "segmentation"),
        ("segmentation nested 200,000 deep", upload(pose, {"segmentation": ("seg.json", nested(200_000).encode())}),
         {}, 422, "segmentation"),
        ("options nested 30,000 deep", upload(pose), opts('{"contacts": ' + nested(30_000) + "}"), 422, "options"),
        ("options ground NaN", upload(pose), opts('{"ground": NaN}'), 422, "options"),
        ("options gamma_shape Infinity", upload(pose), opts('{"gamma_shape": Infinity}'), 422, "options"),
        ("options gamma_shape 1e400", upload(pose), opts('{"gamma_shape": 1e400}'), 422, "options.gamma_shape"),
        ("sequence warm_max_iterations 1e9", {}, {"example": SEQUENCE_EXAMPLE, "sequence": '{"warm_max_iterations": 1e9}'},
         422, "sequence.warm_max_iterations"),
        ("sequence chunk_overlap 1e9", {}, {"example": SEQUENCE_EXAMPLE,
                                            "sequence": '{"chunk_overlap": 1e9, "chunk_frames": 1}'},
         422, "sequence.chunk_overlap"),
        ("sequence overlap >= chunk", {}, {"example": SEQUENCE_EXAMPLE,
                                           "sequence": '{"chunk_overlap": 4, "chunk_frames": 4}'}, 422, "sequence"),
        ("sequence fps NaN", {}, {"example": SEQUENCE_EXAMPLE, "sequence": '{"fps": NaN}'}, 422, "sequence"),
        ("sequence fps 1e-300", {}, {"example": SEQUENCE_EXAMPLE, "sequence": '{"fps": 1e-300}'}, 422,
         "sequence.fps"),
        ("300 snapshots", upload(pose), opts(json.dumps({"snapshot_iterations": list(range(300))})), 422,
         "options.snapshot_iterations"),
    ]


def test_hostile_submissions_get_4xx_fast_and_bounded(client, case_files):
    pid = os.getpid()  # tests/conftest.py's api_url serves the app in a thread of this process
    results = []
    for name, files, data, status, field in _cases(case_files):
        with PeakRss(pid) as rss:
            tic = time.perf_counter()
            if files:
                r = client.post("/v1/jobs", files=files, data=data)
            else:
                r = client.post("/v1/jobs", data=data)
            elapsed = time.perf_counter() - tic
        results.append((name, r.status_code, elapsed, rss.growth))
        assert r.status_code == status, (name, r.text)
        detail = r.json()["detail"]
        assert set(detail) >= {"code", "field", "file", "reason"}, (name, detail)
        assert detail["field"] == field, (name, detail)
        assert elapsed < ANSWER_S, (name, elapsed)
        assert rss.growth < RSS_BUDGET, (name, rss.growth)
        if status == 413:
            assert detail["code"] == "too_large" and "max_" in detail["reason"], (name, detail)
    report = "\n".join(f"{n:40s} {s} {t * 1000:7.0f} ms  +{g / MiB:6.1f} MiB" for n, s, t, g in results)
    print("\n" + report)
    Path(os.environ.get("HOSTILE_REPORT", "/dev/null")).write_text(report + "\n")
