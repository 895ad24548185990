"""What a transfer sets up once from the rest shapes and the options, in height units, for any pose of the source.

All lengths are divided by the character's height (solver.units.character_height of source_rest), so every
step, threshold and energy of a solve is unit-free.
"""
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from solver.errors import InputError
from solver.options import TransferOptions
from solver.segmentation import PartGeometry, Segmentation, part_geometry
from solver.solve.pose import PoseModel, pose_model
from solver.terms.arap import arap_shape
from solver.terms.components import component_bridges
from solver.terms.contact import ContactWeights, seam_free_pairs
from solver.terms.contact_groups import surface_retreat
from solver.terms.inside import rest_overlaps
from solver.terms.pieces import rigid_pieces
from solver.terms.shape import laplacian_shape
from solver.terms.volume import part_volume_gradients, part_volumes
from solver.units import character_height, ground_height, up_vector


@dataclass
class Template:
    """What depends only on the rest shapes and the options, in height units: reused by every pose.

    scale: the character's height (input units per solver unit); ground: the
    ground height in solver units or None; shape: the shape term (its
    factorisation is the costly part of a setup); seam_free: the (part, vertex)
    pairs that may count in any pose (solver.terms.contact.seam_free_pairs);
    target_overlap (k, n): how deep each of them is inside its part in
    target_rest (solver.terms.inside.rest_overlaps), the depth no pose has to undo;
    retreat (n,): how much thinner the target is at each vertex (solver.terms.contact_groups.surface_retreat),
    what tells a pose's girth contacts; pieces: the rigid pieces' vertices (solver.terms.pieces).
    """
    options: TransferOptions
    faces: np.ndarray
    segmentation: Segmentation
    up: np.ndarray
    scale: float
    source_rest: np.ndarray
    target_rest: np.ndarray
    geometry: PartGeometry
    seam_free: np.ndarray
    retreat: np.ndarray
    target_overlap: np.ndarray
    shape: object
    target_volumes: np.ndarray
    rest_volumes: np.ndarray
    model: PoseModel
    weights: ContactWeights
    pieces: tuple
    seconds: float


class RestContacts(NamedTuple):
    """What every pose's contacts are told from (solver.terms.contact_setup), in height units: up (3,); scale:
    the character's height in input units; rest, target (n, 3): source_rest and target_rest (None: a target of
    another topology, not fitted yet); geometry: the parts of rest; seam_free (k, n); retreat (n,) or None."""
    up: np.ndarray
    scale: float
    rest: np.ndarray
    target: np.ndarray | None
    geometry: PartGeometry
    seam_free: np.ndarray
    retreat: np.ndarray | None


def rest_contacts(source_rest: np.ndarray, target_rest: np.ndarray | None, faces: np.ndarray, seg: Segmentation,
                  options: TransferOptions) -> RestContacts:
    """The RestContacts of source_rest and target_rest (n, 3, input units; target_rest None: no target known)."""
    up = up_vector(options.up)
    scale = character_height(source_rest, up)
    if scale <= 0:
        raise InputError("source_rest", "has no extent along the up axis")
    rest = source_rest / scale
    target = None if target_rest is None else target_rest / scale
    geo = part_geometry(faces, seg, rest)
    seam_free = seam_free_pairs(rest, faces, seg, geo, options.seam_margin_ratio)
    retreat = None if target is None else surface_retreat(rest, target, faces, seg.labels, seg.n_parts, up)
    return RestContacts(up, scale, rest, target, geo, seam_free, retreat)


def pose_ground(source_pose: np.ndarray, up: np.ndarray, scale: float, ground) -> float | None:
    """The ground height of source_pose (n, 3, input units) along ``up`` (3,) in height units (``scale``: the
    character's height), or None; ``ground``: options.ground."""
    height = ground_height(source_pose, up, ground)
    return None if height is None else height / scale


def prepare_template(source_rest: np.ndarray, target_rest: np.ndarray, faces: np.ndarray, seg: Segmentation,
                     options: TransferOptions | None = None) -> Template:
    """Set up the solve of any pose of this source onto this target (arrays (n, 3), input units)."""
    o = options or TransferOptions()
    tic = time.perf_counter()
    up, scale, rest, target, geo, seam_free, retreat = rest_contacts(source_rest, target_rest, faces, seg, o)
    if o.shape_term == "arap":
        shape = arap_shape(rest, target, faces, component_bridges(rest, faces),
                           lambda V: part_volume_gradients(V, geo, seg.n_parts),
                           o.arap_proximal, o.gamma_shape, o.shape_offsets)
    else:
        # No bridges: in the Laplacian offsets they distort the body around the eyes (edge error after
        # 300 steps on step_contact_free: 4.0 % without, 10.6 % two-way, 5.8 % one-way), and the
        # explicit step changes the head so gradually that the eyes keep their place in it (2 mm).
        shape = laplacian_shape(rest, target, faces, o.shape_offsets, o.gamma_shape)
    weights = ContactWeights(o.gamma_contact * o.gamma_repulsion, o.gamma_contact * o.gamma_ground_repulsion,
                             o.gamma_contact * o.gamma_attraction, o.gamma_contact * o.gamma_ground_attraction)
    return Template(options=o, faces=faces, segmentation=seg, up=up, scale=scale, source_rest=rest,
                    target_rest=target, geometry=geo, seam_free=seam_free, retreat=retreat,
                    target_overlap=rest_overlaps(target, geo, seam_free, o.inside_test), shape=shape,
                    target_volumes=part_volumes(target, geo, seg.n_parts),
                    rest_volumes=part_volumes(rest, geo, seg.n_parts),
                    model=pose_model(seg, o.root_rotation, o.root_translation), weights=weights,
                    pieces=rigid_pieces(faces, len(rest), seg.labels), seconds=time.perf_counter() - tic)
