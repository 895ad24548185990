"""Non-rigid registration of the source template onto a target of another topology.

The solver needs the target in the source's topology (point-to-point
correspondence). A target with its own mesh is first fitted by the template:
the source's rest mesh is moved onto the target's surface by a similarity
(height, feet, horizontal centre), an affine ICP, then a non-rigid ICP whose
regularisation is a graph Laplacian of the displacement, relaxed in steps
(Amberg et al. 2007 style stiffness schedule). Every ICP step matches both ways:
each template vertex to its closest point on the target (normals within
MATCH_NORMAL_DEG, within MATCH_DISTANCE of the height) and each target vertex to
its closest point on the template, so that a bigger target's belly is filled
as well as the template's own vertices are pulled.

All lengths here are divided by the template's height: the figures do not
depend on the units. The fit needs what any template fit needs: both rest
shapes in the same up axis and roughly the same rest pose (A-pose to A-pose),
and a roughly human target; ``fit_error`` measures how far the target stays
from the fitted template so a failed fit is refused, not solved.
"""
import time
from collections.abc import Callable
from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from solver.segmentation import part_motions
from solver.sparse_solve import factor_spd, nested_dissection
from solver.units import heights
from solver.bvh import Refit, TriangleTree, closest, refit, triangle_tree
from solver.mesh import vertex_adjacency, vertex_normals

# Stiffness schedule of the non-rigid ICP (weight of the displacement Laplacian against unit-weight matches,
# the Laplacian's rows scaled to the mean edge length) and ICP steps per stiffness. Measured on a thin source
# fitted to a heavy target decimated to 60 %: stopping at 0.5 leaves 8 % of the target beyond 1 cm of the
# fit (mean 5.1 mm), at 0.03 none (mean 0.9 mm) in 8.7 s, where trimesh's nricp_amberg with its defaults
# leaves a mean of 11 mm in 55 s.
STIFFNESS = (30.0, 10.0, 3.0, 1.0, 0.3, 0.1, 0.03)
STEPS_PER_STIFFNESS = 2
AFFINE_STEPS = 8
MATCH_NORMAL_DEG = 60.0   # a template-to-target match whose normals differ more is dropped
MATCH_DISTANCE = 0.1      # a match farther than this (in heights) is dropped


@dataclass
class TemplateFit:
    """The source template fitted onto a target of another topology.

    vertices (n, 3): the template's vertices on the target's surface (input
    units, the template's faces); error: fit_error's figures; seconds: the
    fit's wall time.
    """
    vertices: np.ndarray
    error: dict
    seconds: float


def similarity_start(template: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(n, 3) template scaled to the target's height, its lowest point on the target's and its bounding-box
    centre across the up axis on the target's."""
    ht, hs = heights(target, up), heights(template, up)
    scale = (ht.max() - ht.min()) / (hs.max() - hs.min())
    V = template * scale
    centre = lambda X: 0.5 * (X.min(0) + X.max(0))
    shift = centre(target) - centre(V)
    shift -= up * (shift @ up)
    return V + shift + up * (ht.min() - heights(V + shift, up).min())


@dataclass(frozen=True)
class MatchTrees:
    """What every ICP step's matches are found with: the target's face hierarchy at its (fixed) positions and its
    vertex normals, built once; the template's face hierarchy, refitted at each step's positions. libigl's
    point_mesh_squared_distance built both trees on every call: four fifths of a fit's time."""
    target: TriangleTree
    target_fit: Refit
    target_normals: np.ndarray
    template: TriangleTree


def match_trees(V: np.ndarray, F: np.ndarray, Vt: np.ndarray, Ft: np.ndarray) -> MatchTrees:
    """The MatchTrees of the template (V (n, 3) at its start, F) and the target (Vt (k, 3), Ft)."""
    target = triangle_tree(Vt, Ft)
    return MatchTrees(target, refit(target, Vt), vertex_normals(Vt, Ft), triangle_tree(V, F))


def closest_matches(V: np.ndarray, F: np.ndarray, Vt: np.ndarray, Ft: np.ndarray, trees: MatchTrees):
    """Both-way closest-point matches between the template (V, F) and the target (Vt, Ft), height units:
    (template vertex ids (a,), their points on the target (a, 3), target vertex ids (b,), the template faces
    (b,) and barycentric coordinates (b, 3) of their closest points on the template); ``trees``: match_trees."""
    # (a match farther than MATCH_DISTANCE is dropped: no search beyond it; face -1 there, masked below)
    on_target = closest(trees.target, trees.target_fit, Vt, V, MATCH_DISTANCE)
    sq, faces_t, B = on_target.sq, on_target.face, on_target.bary
    C = np.einsum("ij,ijk->ik", B, Vt[Ft[faces_t]])
    Nt = trees.target_normals
    N = vertex_normals(V, F)
    # the normal at the matched point: the target face's vertex normals, barycentric
    Nc = np.einsum("ij,ijk->ik", B, Nt[Ft[faces_t]])
    Nc /= np.linalg.norm(Nc, axis=1, keepdims=True) + 1e-12
    keep = (np.einsum("ij,ij->i", N, Nc) >= np.cos(np.radians(MATCH_NORMAL_DEG))) & (sq <= MATCH_DISTANCE ** 2)
    on_template = closest(trees.template, refit(trees.template, V), V, Vt, MATCH_DISTANCE)
    sq_t, faces_s, Bs = on_template.sq, on_template.face, on_template.bary
    Ns = np.einsum("ij,ijk->ik", Bs, N[F[faces_s]])
    keep_t = (np.einsum("ij,ij->i", Nt, Ns) >= np.cos(np.radians(MATCH_NORMAL_DEG)) * np.linalg.norm(Ns, axis=1)) \
        & (sq_t <= MATCH_DISTANCE ** 2)
    ids = np.flatnonzero(keep)
    ids_t = np.flatnonzero(keep_t)
    return ids, C[ids], ids_t, faces_s[ids_t], Bs[ids_t]


def match_operator(n: int, F: np.ndarray, ids: np.ndarray, faces: np.ndarray, bary: np.ndarray) -> sp.csr_matrix:
    """(a + b, n) rows picking the matched template vertices ``ids`` (a,) and the barycentric points
    (faces (b,), bary (b, 3)) of the target's matches."""
    a, b = len(ids), len(faces)
    rows = np.concatenate([np.arange(a), a + np.repeat(np.arange(b), 3)])
    cols = np.concatenate([ids, F[faces].ravel()])
    vals = np.concatenate([np.ones(a), bary.ravel()])
    return sp.csr_matrix((vals, (rows, cols)), shape=(a + b, n))


def affine_icp(V: np.ndarray, F: np.ndarray, Vt: np.ndarray, Ft: np.ndarray, trees: MatchTrees,
               steps: int = AFFINE_STEPS, check: Callable[[], None] | None = None) -> np.ndarray:
    """(n, 3) V moved by the affine map that best fits its both-way matches on the target, ``steps`` times
    (``trees``: match_trees); ``check()`` before each step (see fit_template)."""
    for _ in range(steps):
        if check is not None:
            check()
        ids, C, ids_t, faces, bary = closest_matches(V, F, Vt, Ft, trees)
        M = match_operator(len(V), F, ids, faces, bary)
        src = M @ V
        dst = np.concatenate([C, Vt[ids_t]])
        X = np.hstack([src, np.ones((len(src), 1))])
        A, *_ = np.linalg.lstsq(X, dst, rcond=None)
        V = np.hstack([V, np.ones((len(V), 1))]) @ A
    return V


def nonrigid_icp(V0: np.ndarray, F: np.ndarray, Vt: np.ndarray, Ft: np.ndarray, trees: MatchTrees,
                 stiffness: tuple[float, ...] = STIFFNESS, steps: int = STEPS_PER_STIFFNESS,
                 check: Callable[[], None] | None = None) -> np.ndarray:
    """(n, 3) V0 deformed onto the target: per stiffness s, ``steps`` times, the V minimising
    s² |L (V − V0)|² + |M V − matches|² (L: the graph Laplacian over the mean edge length, M: match_operator;
    ``trees``: match_trees); ``check()`` before each step (see fit_template)."""
    n = len(V0)
    A = vertex_adjacency(F, n).astype(float)
    deg = np.asarray(A.sum(axis=1)).ravel()
    L = (sp.diags(deg) - A) / np.maximum(deg, 1)[:, None]
    edges = igl.edges(F)
    L = sp.csr_matrix(L / np.linalg.norm(V0[edges[:, 0]] - V0[edges[:, 1]], axis=1).mean())
    LtL = (L.T @ L).tocsr()
    order = nested_dissection(LtL)  # every step's matrix: LtL's pattern holds the matches' (face-mates)
    V = V0.copy()
    for s in stiffness:
        for _ in range(steps):
            if check is not None:
                check()
            ids, C, ids_t, faces, bary = closest_matches(V, F, Vt, Ft, trees)
            M = match_operator(n, F, ids, faces, bary)
            dst = np.concatenate([C, Vt[ids_t]])
            solve = factor_spd((s * s * LtL + M.T @ M + 1e-8 * sp.eye(n)).tocsc(), order)
            V = V0 + solve(M.T @ (dst - M @ V0))
    return V


def fit_error(fitted: np.ndarray, F: np.ndarray, Vt: np.ndarray, threshold: float) -> dict:
    """How far the target's vertices Vt (k, 3) are from the fitted template (fitted, F), input units: mean, max,
    and the fraction farther than ``threshold`` (input units)."""
    d = np.sqrt(igl.point_mesh_squared_distance(Vt, fitted, F)[0])
    return {"mean": float(d.mean()), "max": float(d.max()), "threshold": float(threshold),
            "fraction_beyond_threshold": float(np.mean(d > threshold)), "target_vertices": int(len(Vt))}


def part_fit_errors(fitted: np.ndarray, F: np.ndarray, Vt: np.ndarray, labels: np.ndarray, parts,
                    threshold: float) -> dict:
    """{part: {"vertices", "mean", "max", "fraction_beyond_threshold"}}: fit_error's figures of the target's
    vertices Vt (k, 3) by the part (``labels`` (n,) of the template's vertices, named ``parts``) of the fitted
    template's face each is closest to (the face's first corner's part), worst fraction first."""
    d2, face, _ = igl.point_mesh_squared_distance(Vt, fitted, F)
    d, part = np.sqrt(d2), labels[F[face, 0]]
    out = {}
    for p in np.unique(part):
        mine = d[part == p]
        out[parts[int(p)]] = {"vertices": int(len(mine)), "mean": float(mine.mean()), "max": float(mine.max()),
                              "fraction_beyond_threshold": float(np.mean(mine > threshold))}
    return dict(sorted(out.items(), key=lambda kv: -kv[1]["fraction_beyond_threshold"]))


def part_turns(template: np.ndarray, fitted: np.ndarray, labels: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """(k,) degrees each part turned from the template (n, 3) to the fitted template (n, 3), relative to its
    parent part (``parent`` (k,), -1 for the root, whose own turn is 0): best-fit part rotations
    (solver.segmentation.part_motions), so a body fitted in the template's rest pose turns a few degrees, an arm
    raised from an A-pose to a T-pose tens."""
    R, _ = part_motions(template, fitted, labels, len(parent))
    relative = np.swapaxes(R[np.maximum(parent, 0)], 1, 2) @ R
    relative[parent < 0] = np.eye(3)
    return np.degrees(np.linalg.norm(Rotation.from_matrix(relative).as_rotvec(), axis=1))


def fit_template(template: np.ndarray, F: np.ndarray, target: np.ndarray, target_faces: np.ndarray,
                 up: np.ndarray, threshold_ratio: float, check: Callable[[], None] | None = None) -> TemplateFit:
    """Fit the template (template (n, 3), F (m, 3)) onto the target mesh (target (k, 3), target_faces (l, 3)),
    both in input units with up axis ``up``; ``threshold_ratio``: the fit-error threshold in target heights.
    ``check()`` is called before every ICP step (0.1–0.4 s apart on 13.7k vertices); what it raises stops
    the fit (a job's cancel)."""
    tic = time.perf_counter()
    ht = heights(target, up)
    height = float(ht.max() - ht.min())
    V = similarity_start(template, target, up) / height
    Vt = target / height
    trees = match_trees(V, F, Vt, target_faces)
    V = affine_icp(V, F, Vt, target_faces, trees, check=check)
    V = nonrigid_icp(V, F, Vt, target_faces, trees, check=check)
    fitted = V * height
    return TemplateFit(fitted, fit_error(fitted, F, target, threshold_ratio * height), time.perf_counter() - tic)
