"""Quality measures of a transfer result, identical for the solver and every baseline.

Every measure reuses the solver's own definitions, so a number here means what
the solver optimised (or failed to):

- thresholds: the contact threshold t = contact_threshold_ratio × height and
  the seam margin = seam_margin_ratio × height, with height the extent of
  source_rest along the up axis; the ground is options.ground ('auto': lowest
  point of source_pose).
- inside test: always libigl's winding number, whatever options.inside_test
  says, so that the 'paper' preset (ray parity) and the 'default' preset are
  measured the same way; a vertex counts as inside (or below the ground)
  when deeper than DEPTH_TOLERANCE of the height.
- which (part, vertex) pairs count: solver.terms.contact.checked_pairs. A vertex
  inside a NON-adjacent part always counts, even where the source pose
  already does it. A vertex inside an ADJACENT part counts only away from
  their shared seam (beyond the margin, on source_rest) and where source_pose
  is not already inside it: such folds (a bent knee) are part of the pose.
- contacts: solver.terms.contact_setup on source_pose with t, as the solver records
  and holds them: between non-adjacent parts (adjacent parts touch at their joint's
  fold) unless options.adjacent_contacts. A pair
  (vertex i, closest vertex j) is kept when i is within 2t of the surface
  point it touched in source_pose (the same barycentric point of the same
  face, followed into the result: the point the solver's attraction holds it
  to); a ground contact when it is within 2t of the ground. The surface point
  rather than vertex j, because |v_i − v_j| exceeds 2t for a few pairs of
  source_pose itself where faces are large.

Lengths are reported in thousandths of the input's units (``*_mm``: millimetres
for meshes in metres, the project's convention); ratios in percent.
"""
from dataclasses import dataclass

import igl
import numpy as np
from scipy.spatial.transform import Rotation

from solver.io.cases import Case, case_inputs
from solver.terms.contact import KEPT_FACTOR, SUNK_VERTICES, SourceContacts, kept_flags, seam_free_pairs
from solver.units import character_height, ground_height, heights, up_vector
from solver.terms.contact_groups import ContactGroup, group_summaries, held_part_pairs, surface_retreat
from solver.terms.contact_setup import contact_setup
from solver.terms.inside import DEPTH_TOLERANCE, Penetrations, find_penetrations, rest_overlaps
from solver.options import TransferOptions
from solver.terms.pieces import rigid_pieces
from solver.segmentation import PartGeometry, Segmentation, part_geometry, part_motions
from solver.mesh import edge_lengths
from solver.io.transfer_inputs import TransferInputs
from solver.terms.volume import part_volumes

INSIDE_TEST = "winding"
MM = 1000.0        # input units (metres) to the reported thousandths (millimetres)


@dataclass(frozen=True)
class MetricSetup:
    """What the measures need from the case alone, computed once and shared by every method.

    faces (m, 3); labels (n,); geo: the closed parts; testable (k, n): counted
    (part, vertex) pairs; target_overlap (k, n): their depth inside their part
    in target_rest, which does not count (solver.terms.inside.rest_overlaps); recorded: every contact of source_pose (with the
    surface point each pair touched); groups: their groups, with what the
    options hold; contacts: the held ones; up (3,);
    ground height or None, the character's height, contact threshold t and
    seam margin, in input units; target_edges (e,) and target_volumes (k,) of
    target_rest; piece_edges: the indices of each rigid piece's edges among them (solver.terms.pieces).
    """
    faces: np.ndarray
    labels: np.ndarray
    parts: tuple[str, ...]
    segmentation: Segmentation
    geo: PartGeometry
    testable: np.ndarray
    target_overlap: np.ndarray
    source_pose: np.ndarray
    recorded: SourceContacts
    groups: list[ContactGroup]
    contacts: SourceContacts
    up: np.ndarray
    ground: float | None
    height: float
    t: float
    margin: float
    target_edges: np.ndarray
    target_volumes: np.ndarray
    piece_edges: tuple


def piece_edges(F: np.ndarray, n: int, labels: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Each rigid piece's edges (solver.terms.pieces, ``labels`` (n,) the part of each vertex), as indices into
    edge_lengths' edges of F."""
    E = igl.edges(F)
    return tuple(np.flatnonzero(np.isin(E, p).all(axis=1)) for p in rigid_pieces(F, n, labels))


def metric_setup(inputs: TransferInputs, options: TransferOptions) -> MetricSetup:
    """Thresholds, counted pairs, source contacts and target measures of one case."""
    up = up_vector(options.up)
    height = character_height(inputs.source_rest, up)
    t, margin = options.contact_threshold_ratio * height, options.seam_margin_ratio * height
    seg, F = inputs.segmentation, inputs.faces
    geo = part_geometry(F, seg, inputs.source_rest)
    ground = ground_height(inputs.source_pose, up, options.ground)
    found = contact_setup(inputs.source_rest, inputs.source_pose, F, seg, geo,
                          seam_free_pairs(inputs.source_rest, F, seg, geo, margin), options, ground,
                          surface_retreat(inputs.source_rest, inputs.target_rest, F, seg.labels, seg.n_parts, up),
                          height, INSIDE_TEST)
    testable, recorded, groups = found
    return MetricSetup(faces=F, labels=seg.labels, parts=seg.parts, segmentation=seg, geo=geo, testable=testable,
                       target_overlap=rest_overlaps(inputs.target_rest, geo, testable, INSIDE_TEST),
                       source_pose=inputs.source_pose, recorded=recorded, groups=groups, contacts=found.held,
                       up=up, ground=ground, height=height, t=t, margin=margin,
                       target_edges=edge_lengths(inputs.target_rest, F),
                       target_volumes=part_volumes(inputs.target_rest, geo, seg.n_parts),
                       piece_edges=piece_edges(F, len(inputs.source_rest), seg.labels))


def _depth_summary(vertex: np.ndarray, depth: np.ndarray, n: int) -> dict:
    """Count, fraction of n, max and mean depth (mm) of the distinct vertices, each at its deepest."""
    deepest = np.zeros(n)
    np.maximum.at(deepest, vertex, depth)
    hit = np.unique(vertex)
    return {"vertices": int(len(hit)), "fraction": len(hit) / n,
            "max_depth_mm": float(deepest[hit].max() * MM) if len(hit) else 0.0,
            "mean_depth_mm": float(deepest[hit].mean() * MM) if len(hit) else 0.0}


def counted_penetrations(V: np.ndarray, setup: MetricSetup) -> tuple[Penetrations, np.ndarray]:
    """Penetrations of V among the counted pairs, and (m,) bool: whether each is into an adjacent part."""
    pens = find_penetrations(V, setup.geo, setup.testable, INSIDE_TEST, setup.target_overlap).deeper_than(
        DEPTH_TOLERANCE * setup.height)
    return pens, setup.geo.adjacency[setup.labels[pens.vertex], pens.part]


def penetration_metrics(V: np.ndarray, setup: MetricSetup) -> dict:
    """Vertices inside non-adjacent parts, inside adjacent parts off the seam, and below the ground."""
    pens, adjacent = counted_penetrations(V, setup)
    out = {"non_adjacent": _depth_summary(pens.vertex[~adjacent], pens.depth[~adjacent], len(V)),
           "adjacent_off_seam": _depth_summary(pens.vertex[adjacent], pens.depth[adjacent], len(V)),
           "below_ground": None}
    if setup.ground is not None:
        below = setup.ground - heights(V, setup.up)
        sunk = below > DEPTH_TOLERANCE * setup.height
        out["below_ground"] = {"vertices": int(sunk.sum()),
                               "max_depth_mm": float(below[sunk].max() * MM) if sunk.any() else 0.0}
    return out


def kept_contacts(V: np.ndarray, setup: MetricSetup,
                  contacts: SourceContacts | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(c,) bool per contact pair and (g,) per ground contact of ``contacts`` (default: the held ones):
    still within 2t in V."""
    return kept_flags(V, setup.contacts if contacts is None else contacts, KEPT_FACTOR * setup.t, setup.up,
                      setup.ground)


def contact_metrics(V: np.ndarray, setup: MetricSetup) -> dict:
    """How many of the held contact pairs and ground contacts of source_pose are kept (fraction None when
    there are none), and every contact group with the fraction of it kept."""
    pairs, ground = kept_contacts(V, setup)
    return {"pairs": int(len(pairs)), "pairs_kept": int(pairs.sum()),
            "pairs_kept_fraction": float(pairs.mean()) if len(pairs) else None,
            "ground": int(len(ground)), "ground_kept": int(ground.sum()),
            "ground_kept_fraction": float(ground.mean()) if len(ground) else None,
            "groups": group_summaries(setup.groups, setup.recorded, setup.source_pose,
                                      *kept_contacts(V, setup, setup.recorded))}


def shape_metrics(V: np.ndarray, setup: MetricSetup) -> dict:
    """Relative edge-length error against target_rest (mean, p95) and per-part volume error (mean, max), in %."""
    edge = np.abs(edge_lengths(V, setup.faces) / setup.target_edges - 1.0) * 100
    vol = np.abs(part_volumes(V, setup.geo, len(setup.parts)) / setup.target_volumes - 1.0) * 100
    # a rigid piece's stretch: the mean edge error over its own edges, of the piece that stretched most
    piece_edges = [edge[e].mean() for e in setup.piece_edges]
    return {"edge_error_mean_pct": float(edge.mean()), "edge_error_p95_pct": float(np.percentile(edge, 95)),
            "volume_error_mean_pct": float(vol.mean()), "volume_error_max_pct": float(vol.max()),
            "volume_error_worst_part": setup.parts[int(np.argmax(vol))], "pieces": len(setup.piece_edges),
            "pieces_edge_error_max_pct": float(max(piece_edges)) if piece_edges else None}


def pose_error(V: np.ndarray, reference: np.ndarray) -> dict:
    """Mean and max distance (mm) between corresponding vertices of V and ``reference``, both (n, 3)."""
    d = np.linalg.norm(V - reference, axis=1) * MM
    return {"error_mean_mm": float(d.mean()), "error_max_mm": float(d.max())}


def chain_parts(reference: np.ndarray, setup: MetricSetup) -> np.ndarray:
    """(k,) bool: the parts on a contact chain, the tree path between the two parts of a held contact or of
    two parts that ``reference`` (n, 3; the naive transfer) sinks into each other by SUNK_VERTICES or more."""
    pens, _ = counted_penetrations(reference, setup)
    sunk, count = np.unique(np.column_stack([setup.labels[pens.vertex], pens.part]), axis=0, return_counts=True)
    pairs = np.vstack([held_part_pairs(setup.groups, setup.recorded, setup.labels),
                       sunk[count >= SUNK_VERTICES]])
    return setup.segmentation.chains(pairs)


def naturalness(V: np.ndarray, reference: np.ndarray, setup: MetricSetup, every_part: bool = False) -> dict:
    """How far the pose of V (n, 3) drifted from ``reference`` (n, 3; the naive transfer) where nothing asked.

    Each part's angle is that of the best-fit rotation (Kabsch) of the part from the reference onto V. The
    off-chain parts are those on no contact chain (chain_parts), or every part with ``every_part`` (where the
    reference is the ground truth). Head and feet shifts: distance of those parts' centroids (parts named
    ``head`` and ``foot*``) from the reference's once the root parts' centroids are aligned, in mm; stance:
    the distance between the two feet's centroids over the reference's.
    """
    names, labels = setup.parts, setup.labels
    R, _ = part_motions(reference, V, labels, len(names))
    angle = np.degrees(Rotation.from_matrix(R).magnitude())
    chain = np.zeros(len(names), bool) if every_part else chain_parts(reference, setup)
    off = np.flatnonzero(~chain & (np.bincount(labels, minlength=len(names)) > 0))
    centre = np.array([[X[labels == p].mean(axis=0) for p in range(len(names))] for X in (V, reference)])
    centre[0] += centre[1, setup.segmentation.root] - centre[0, setup.segmentation.root]
    shift = np.linalg.norm(centre[0] - centre[1], axis=1) * MM
    head = [p for p, name in enumerate(names) if name == "head"]
    feet = [p for p, name in enumerate(names) if name.startswith("foot")]
    stance = None
    if len(feet) == 2:
        stance = float(np.linalg.norm(centre[0, feet[0]] - centre[0, feet[1]])
                       / max(np.linalg.norm(centre[1, feet[0]] - centre[1, feet[1]]), 1e-300))
    return {"off_chain_max_deg": float(angle[off].max()) if len(off) else 0.0,
            "off_chain_mean_deg": float(angle[off].mean()) if len(off) else 0.0,
            "off_chain_worst_part": names[off[np.argmax(angle[off])]] if len(off) else None,
            "chain": [names[p] for p in np.flatnonzero(chain)],
            "part_angles_deg": {names[p]: float(angle[p]) for p in range(len(names))},
            "head_shift_mm": float(shift[head].max()) if head else None,
            "feet_shift_mm": float(shift[feet].mean()) if feet else None,
            "stance_ratio": stance}


def measure(V: np.ndarray, setup: MetricSetup) -> dict:
    """Every measure that needs no ground truth, JSON-ready."""
    return {"penetration": penetration_metrics(V, setup), "contacts": contact_metrics(V, setup),
            "shape": shape_metrics(V, setup),
            "thresholds": {"contact_t_mm": setup.t * MM, "kept_within_mm": KEPT_FACTOR * setup.t * MM,
                           "seam_margin_mm": setup.margin * MM,
                           "ground": None if setup.ground is None else setup.ground * MM,
                           "inside_test": INSIDE_TEST}}


def quality_report(inputs: TransferInputs, vertices: np.ndarray, options: TransferOptions) -> dict:
    """JSON-ready quality measures of the result ``vertices`` (n, 3) on ``inputs``, with options' thresholds."""
    return measure(np.asarray(vertices, dtype=np.float64), metric_setup(inputs, options))


def evaluate_case(case: Case, vertices: np.ndarray, options: TransferOptions,
                  setup: MetricSetup | None = None) -> dict:
    """quality_report on a bundled case, plus the pose error against target_pose_naive where it is ground truth.

    setup: a metric_setup of this case and options, to share it between several results.
    """
    V = np.asarray(vertices, dtype=np.float64)
    setup = setup or metric_setup(case_inputs(case), options)
    report = measure(V, setup)
    naive = case.meshes.get("target_pose_naive")
    report["pose"] = pose_error(V, naive) if case.naive_is_ground_truth else None
    report["naturalness"] = None if naive is None else naturalness(V, naive, setup, case.naive_is_ground_truth)
    return report
