"""Bundled example cases: one folder per case.

A case folder holds
  case.npz           faces (m, 3) int32 and source_rest, source_pose, target_rest,
                     target_pose_naive (n, 3) float32, metres, Y up;
  segmentation.json  the segmentation (see solver.segmentation);
  case.json          name, description, up, ground, naive_is_ground_truth,
                     intended_contacts (pairs of part names) and the body-model
                     parameters that made it.
"""
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from solver.errors import InputError
from solver.options import TransferOptions, preset_options
from solver.io.transfer_inputs import TransferInputs, validate_inputs
from solver.io.meshes import mesh_arrays

MESH_KEYS = ("source_rest", "source_pose", "target_rest", "target_pose_naive")


@dataclass
class Case:
    name: str
    path: Path
    faces: np.ndarray
    meshes: dict[str, np.ndarray]
    segmentation: dict
    info: dict = field(default_factory=dict)

    @property
    def naive_is_ground_truth(self) -> bool:
        return bool(self.info.get("naive_is_ground_truth", False))


def load_case(path) -> Case:
    """Load the case folder ``path``; every array as float64/int64."""
    path = Path(path)
    npz_path = path / "case.npz"
    if not npz_path.exists():
        raise InputError(str(path), "not a case folder (no case.npz)")
    with np.load(npz_path) as data:
        faces = data["faces"].astype(np.int64)
        meshes = {k: data[k].astype(np.float64) for k in MESH_KEYS if k in data}
    segmentation = json.loads((path / "segmentation.json").read_text())
    info_path = path / "case.json"
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    return Case(name=info.get("name", path.name), path=path, faces=faces, meshes=meshes,
                segmentation=segmentation, info=info)


def list_cases(root) -> list[Path]:
    """Case folders under ``root``, sorted by name."""
    return sorted(p.parent for p in Path(root).glob("*/case.npz"))


def case_inputs(case: Case, target: trimesh.Trimesh | None = None) -> TransferInputs:
    """The case's three input meshes and segmentation as validated TransferInputs; ``target``: a target mesh
    of one's own (read_trimesh) instead of the case's target_rest."""
    meshes = {k: (case.meshes[k], case.faces) for k in ("source_rest", "source_pose", "target_rest")}
    if target is not None:
        meshes["target_rest"] = mesh_arrays(target)
    return validate_inputs(meshes, case.segmentation, f"{case.path}/segmentation.json", target)


def case_options(case: Case, preset: str = "default", **overrides) -> TransferOptions:
    """Options of ``preset`` with the case's up axis and ground (case.json), then ``overrides``."""
    return preset_options(preset, **{"up": case.info.get("up"), "ground": case.info.get("ground"), **overrides})
