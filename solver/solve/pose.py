"""The rigid pose step: rotations of the part tree about its joints (and a root translation).

A small rotation θ_P about joint c_P moves every vertex x of P's subtree by
θ_P × (x − c_P), so the residual u·(x_A − x_B) has the exact derivative
(x_A − c_P) × u − (x_B − c_P) × u with respect to θ_P at θ = 0; no autodiff.
"""
from dataclasses import dataclass

import numba
import numpy as np
from numba import boolean, float64, int64
from scipy.spatial.transform import Rotation

from solver.options import TransferOptions
from solver.segmentation import Segmentation, part_motions
from solver.part_sums import part_moments
from solver.terms.contact import Residuals


@dataclass(frozen=True)
class PoseModel:
    """Which parts rotate, the ancestor table and the part of every vertex.

    rotating (r,) part indices with a rotation variable; parent (k,) each part's
    parent (-1: the root); ancestors (k, k) bool; labels (n,) the part of every
    vertex; order: parts root first; translate: whether a translation follows.
    """
    rotating: np.ndarray
    parent: np.ndarray
    ancestors: np.ndarray
    labels: np.ndarray
    order: np.ndarray
    translate: bool

    @property
    def n_vars(self) -> int:
        return 3 * len(self.rotating) + (3 if self.translate else 0)


def pose_model(seg: Segmentation, root_rotation: bool, root_translation: bool) -> PoseModel:
    anc = seg.ancestors()
    rotating = np.array([p for p in seg.order() if p != seg.root or root_rotation], dtype=np.int64)
    return PoseModel(rotating=rotating, parent=np.asarray(seg.parent, np.int64), ancestors=anc,
                     labels=np.ascontiguousarray(seg.labels, dtype=np.int64), order=seg.order(),
                     translate=root_translation)


def pose_deviation(V: np.ndarray, rest: np.ndarray, turns: np.ndarray, labels: np.ndarray, model: PoseModel,
                   held_in_world: np.ndarray) -> np.ndarray:
    """(r, 3) rotation vector, per rotating part, in world axes, that takes each part of V (n, 3), turned from
    ``rest`` (n, 3), back to the source's turn: ``turns`` (k, 3, 3) are the source's best-fit part rotations
    from its rest shape (part_motions), and a part turns like its source part relative to its parent as V
    has it, or in the world where ``held_in_world`` (k,) bool (a part the contacts carry along but do not
    need keeps its own orientation; the root always does)."""
    R, _ = part_motions(rest, V, labels, len(model.parent))
    parent = np.maximum(model.parent, 0)
    relative = R[parent] @ turns[parent].transpose(0, 2, 1) @ turns
    wanted = np.where((held_in_world | (model.parent < 0))[:, None, None], turns, relative)
    p = model.rotating
    return Rotation.from_matrix(R[p] @ wanted[p].transpose(0, 2, 1)).as_rotvec()


def residual_jacobian(res: Residuals, V: np.ndarray, labels: np.ndarray, joints: np.ndarray,
                      model: PoseModel) -> np.ndarray:
    """(m, n_vars) derivative of every residual with respect to the pose variables at θ = 0.

    (x − c_p) × u = x × u − c_p × u, so for every rotating part p: on_a·(x_A × u) − Σ_corners w·on_B·(x_B × u)
    − (on_a − Σ_corners w·on_B)·(c_p × u), on_a and on_B whether p is the part of A (of B's corner) or an
    ancestor of it; the translation's columns are u where there is no B. Compiled (``_jacobian``): in numpy
    the (m, r, 3) temporaries of the two calls an iteration cost 5 % of a contact solve.
    """
    J = _jacobian(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(labels, dtype=np.int64),
                  np.ascontiguousarray(joints, dtype=np.float64), model.rotating, model.ancestors,
                  res.a.astype(np.int64), np.ascontiguousarray(res.b_faces, dtype=np.int64),
                  np.ascontiguousarray(res.b_bary, dtype=np.float64), res.has_b.astype(np.bool_),
                  np.ascontiguousarray(res.u, dtype=np.float64))
    if not model.translate:
        return J
    return np.hstack([J, res.u * (1.0 - res.has_b)[:, None]])


@numba.njit((float64[:, ::1], int64[::1], float64[:, ::1], int64[::1], boolean[:, ::1], int64[::1], int64[:, ::1],
             float64[:, ::1], boolean[::1], float64[:, ::1]), cache=True)
def _jacobian(V, labels, joints, rotating, ancestors, a, b_faces, b_bary, has_b, u):
    """(m, 3r) the rotation columns of residual_jacobian."""
    m, r = len(a), len(rotating)
    J = np.zeros((m, 3 * r))
    for i in range(m):
        for k in range(r):
            p = rotating[k]
            # Σ_points w (x × u) − moved (c_p × u) = (Σ_points w x − moved c_p) × u
            moved = 1.0 if ancestors[p, labels[a[i]]] else 0.0
            y0, y1, y2 = moved * V[a[i], 0], moved * V[a[i], 1], moved * V[a[i], 2]
            if has_b[i]:
                for corner in range(3):
                    v = b_faces[i, corner]
                    if ancestors[p, labels[v]]:
                        w = b_bary[i, corner]
                        y0, y1, y2 = y0 - w * V[v, 0], y1 - w * V[v, 1], y2 - w * V[v, 2]
                        moved -= w
            y0, y1, y2 = y0 - moved * joints[p, 0], y1 - moved * joints[p, 1], y2 - moved * joints[p, 2]
            J[i, 3 * k] = y1 * u[i, 2] - y2 * u[i, 1]
            J[i, 3 * k + 1] = y2 * u[i, 0] - y0 * u[i, 2]
            J[i, 3 * k + 2] = y0 * u[i, 1] - y1 * u[i, 0]
    return J


def pose_gradient(res: Residuals, V: np.ndarray, labels: np.ndarray, joints: np.ndarray,
                  model: PoseModel) -> tuple[np.ndarray, np.ndarray]:
    """Gradient of Σ w r² over the pose variables, with the Jacobian it used."""
    J = residual_jacobian(res, V, labels, joints, model)
    return 2.0 * J.T @ (res.weight * res.values(V)), J


def displacement_metric(V: np.ndarray, labels: np.ndarray, joints: np.ndarray, model: PoseModel,
                        counted: np.ndarray | None = None) -> np.ndarray:
    """(3r, 3r) block-diagonal M: δ_aᵀ M_aa δ_a = Σ over part a's subtree of |displacement|² that
    rotating part a alone by δ_a causes (r rotating parts), counting only the vertices of the parts
    ``counted`` (k,) bool (default: all).

    M_aa = Σ_v [|r|² I − r rᵀ], r = v − c_a over the subtree, from per-subtree sums
    (count, Σv, Σvvᵀ). Only the diagonal blocks: the coupled metric would make a
    child counter-rotate to keep still whatever its parent moves.
    """
    n_parts = len(model.order)
    w = np.ones(n_parts) if counted is None else counted.astype(float)
    count, first, _, second = part_moments(V, V, model.labels, n_parts)
    anc = model.ancestors * w  # [a, p]: a is p or above it (p counted), so rows sum the counted subtrees
    count, first, second = anc @ count, anc @ first, np.einsum("ap,pij->aij", anc, second)
    a = model.rotating
    c, N, S1, S2 = joints[a], count[a], first[a], second[a]
    S1c = S1[:, :, None] * c[:, None, :]
    outer = S2 - S1c - np.swapaxes(S1c, 1, 2) + N[:, None, None] * c[:, :, None] * c[:, None, :]
    blocks = np.trace(outer, axis1=1, axis2=2)[:, None, None] * np.eye(3) - outer
    M = np.zeros((len(a), 3, len(a), 3))
    M[np.arange(len(a)), :, np.arange(len(a)), :] = blocks
    return M.reshape(3 * len(a), 3 * len(a))


def prior_metric(V: np.ndarray, labels: np.ndarray, joints: np.ndarray, model: PoseModel, chain: np.ndarray,
                 weight: float, chain_fraction: float) -> np.ndarray:
    """(3r, 3r) weights of the pose prior: ``weight`` × the mean squared displacement that each joint's turn
    causes to the parts on no contact chain (``chain`` (k,) bool), plus ``chain_fraction`` of what it causes
    to the chain's own parts.

    A turn is thus as dear as the body it moves that no contact asked to move: the upper arm of a hand on a
    hip moves only its chain and turns freely, the chest carries the head and the other arm along, so the
    contact is met by the limb unless the limb cannot meet it.
    """
    off = displacement_metric(V, labels, joints, model, ~chain)
    on = displacement_metric(V, labels, joints, model, chain)
    return weight * (off + chain_fraction * on) / len(V)


def free_turn_prior(V: np.ndarray, labels: np.ndarray, joints: np.ndarray, model: PoseModel, chain: np.ndarray,
                    held: Residuals, weight: float, tolerance: float) -> np.ndarray:
    """(3r, 3r) the pose prior on the turns of the contact chains that move little of what holds them.

    ``held``: rows whose displacement the contacts fix (the held pairs along three axes, the active
    repulsions). For each chain joint on its own, the generalised eigenvectors of the rows' metric against
    displacement_metric's give its turns and, as eigenvalues λ, the ratio of the rows' mean squared
    displacement to the body's; each turn is held to the source's with ``weight`` × the body's mean squared
    displacement (as prior_metric holds the rest of the body) × 1/√(1 + (λ/``tolerance``)²): in full where
    it moves no contact (the elbow's swing about the line from the shoulder to a held hand), not at all
    where it is what meets the contacts. Without it only the step's damping held those turns and the swing
    went where the path took it; the weight falls off smoothly, since a cut-off made the result jump
    wherever a small change of the target carried a turn across it.
    """
    k = 3 * len(model.rotating)
    P = np.zeros((k, k))
    on = np.flatnonzero(np.repeat(chain[model.rotating], 3))
    if len(on) == 0 or len(held.a) == 0:
        return P
    J = residual_jacobian(held, V, labels, joints, model)[:, on]
    rows = J.T @ J / max(int(np.sum(held.kind == 2)) // 3, 1)
    body = displacement_metric(V, labels, joints, model)[np.ix_(on, on)] / len(V)
    # joint by joint (all together, free combinations mixed the root into an arm): the 3×3 diagonal blocks,
    # each generalised problem R v = λ B v made standard by B's Cholesky factor L, all joints in one call
    q = np.arange(len(on) // 3)
    block = (3 * q[:, None, None] + np.arange(3)[None, :, None], 3 * q[:, None, None] + np.arange(3)[None, None, :])
    R, B = rows[block], body[block]
    B = B + 1e-12 * np.trace(B, axis1=1, axis2=2)[:, None, None] * np.eye(3)
    L_inv = np.linalg.inv(np.linalg.cholesky(B))
    ratio, y = np.linalg.eigh(L_inv @ R @ np.swapaxes(L_inv, 1, 2))
    vectors = np.swapaxes(L_inv, 1, 2) @ y  # vᵀ B v = 1, as scipy's eigh(R, B) has them
    free = B @ vectors * (1.0 + (np.maximum(ratio, 0.0) / tolerance) ** 2)[:, None, :] ** -0.5
    P[on[block[0]], on[block[1]]] = weight * free @ np.swapaxes(free, 1, 2)
    return P


def held_rows(contacts, res: Residuals) -> Residuals:
    """The Residuals whose displacement the contacts fix (see free_turn_prior): every held pair of
    ``contacts`` (SourceContacts) along the three axes, and the repulsions among ``res``."""
    m = len(contacts.pairs)
    push = res.kind == 0
    a = np.concatenate([np.repeat(contacts.pairs[:, 0], 3), res.a[push]])
    u = np.concatenate([np.tile(np.eye(3), (m, 1)), res.u[push]])
    return Residuals(a, np.concatenate([np.repeat(contacts.faces, 3, axis=0), res.b_faces[push]]),
                     np.concatenate([np.repeat(contacts.bary, 3, axis=0), res.b_bary[push]]),
                     np.concatenate([np.ones(3 * m, bool), res.has_b[push]]), u, np.zeros(len(a)),
                     np.ones(len(a)), np.concatenate([np.full(3 * m, 2), np.zeros(push.sum(), np.int64)]))


class RotationBounds:
    """Per-part bound on the rotation of one pose step, against chattering at a contact.

    A part whose step turns against its previous one (its rotation vectors have a
    negative dot product: it is bouncing between a penetration and a lost contact)
    gets its bound halved at once; while it keeps its direction the bound grows
    back by 1.2× per step, up to ``cap`` radians. Without it a hand pressed on a hip rocked by the
    full 0.05 rad cap every iteration and the solve never settled.
    """

    def __init__(self, n_rotating: int, cap: float, adaptive: bool):
        self.cap, self.adaptive = cap, adaptive
        self.bound = np.full(n_rotating, cap)
        self.previous = np.zeros((n_rotating, 3))

    def limits(self, rot: np.ndarray) -> np.ndarray:
        """(r,) bounds for the proposed rotations ``rot`` (r, 3), updated by their agreement with the last step."""
        if self.adaptive:
            turned = np.einsum("rj,rj->r", rot, self.previous) < 0
            self.bound = np.where(turned, 0.5 * self.bound, np.minimum(1.2 * self.bound, self.cap))
        return self.bound

    def taken(self, rot: np.ndarray) -> None:
        """Remember the rotations (r, 3) actually taken (after the bounds)."""
        moved = np.linalg.norm(rot, axis=1) > 0
        self.previous[moved] = rot[moved]


@dataclass(frozen=True)
class PoseStepOptions:
    """How a pose step is taken (TransferOptions' pose_* fields): method 'gauss-newton' or 'gradient';
    learning_rate: the gradient step (height units); damping: the Gauss-Newton step's Levenberg damping;
    max_shift: the largest root translation of a step (height units); translation_damping: the translation's
    Levenberg damping relative to the rotations' (0: undamped)."""
    method: str = "gauss-newton"
    learning_rate: float = 0.01
    damping: float = 0.1
    max_shift: float = 0.02
    translation_damping: float = 0.0

    @classmethod
    def of(cls, options: TransferOptions) -> "PoseStepOptions":
        return cls(options.pose_step, options.pose_learning_rate, options.pose_damping, options.pose_max_shift,
                   options.pose_translation_damping)


@dataclass(frozen=True)
class PosePrior:
    """The pull of the joints back to the source's turns: deviation (r, 3) (see pose_deviation) and its
    weights metric (3r, 3r) (see prior_metric)."""
    deviation: np.ndarray
    metric: np.ndarray


def pose_step(res: Residuals, V: np.ndarray, joints: np.ndarray, model: PoseModel, bounds: RotationBounds,
              step: PoseStepOptions, prior: PosePrior | None = None) -> np.ndarray:
    """(n_vars,) one step on the pose variables of V (n, 3) about ``joints`` (k, 3): plain gradient descent
    or damped Gauss-Newton (step.method).

    Each part's rotation is clamped to its bound in ``bounds`` (radians) and the
    translation to step.max_shift (solver units), so the linearisation holds.
    With a ``prior`` the Gauss-Newton step also lowers (d + δ)ᵀ P (d + δ) (d its deviation, P its metric), so
    that a joint turns away from the source's turn only as far as a contact needs it to.
    """
    labels = model.labels
    pulled = prior is not None and step.method == "gauss-newton"
    if len(res.a) == 0 and not pulled:
        return np.zeros(model.n_vars)
    grad, J = pose_gradient(res, V, labels, joints, model)
    if step.method == "gradient":
        delta = -step.learning_rate * grad
    else:
        H = J.T @ (res.weight[:, None] * J)
        # Levenberg damping by how much of the body each rotation moves: among the rotations that
        # fix the contacts it prefers those that move the least of it (the forearm rather than
        # the spine), and it is independent of the world axes.
        M = displacement_metric(V, labels, joints, model)
        D = np.zeros_like(H)
        k = 3 * len(model.rotating)
        if pulled:
            H[:k, :k] += prior.metric
            grad = grad.copy()
            grad[:k] += 2.0 * prior.metric @ prior.deviation.ravel()
        D[:k, :k] = M * (np.trace(H) / max(np.trace(M), 1e-300))
        if model.translate:
            # Undamped (translation_damping 0), moving the whole body changes no joint angle, so when both
            # could lower a floating foot the step prefers it to bending a leg. Damped, a shift costs what a
            # rotation moving every vertex by as much does.
            scale = step.translation_damping * len(V) * np.trace(H) / max(np.trace(M), 1e-300)
            D[k:, k:] = np.eye(3) * max(scale, 1e-12 * (np.trace(H) / len(H) + 1e-12))
        delta = -np.linalg.solve(H + step.damping * D + 1e-12 * np.eye(len(H)), 0.5 * grad)
    rot = delta[:3 * len(model.rotating)].reshape(-1, 3)
    angle = np.linalg.norm(rot, axis=1, keepdims=True)
    rot *= np.minimum(1.0, bounds.limits(rot)[:, None] / np.maximum(angle, 1e-300))
    bounds.taken(rot)
    if model.translate:
        shift = np.linalg.norm(delta[-3:])
        delta[-3:] *= min(1.0, step.max_shift / max(shift, 1e-300))
    return delta


def apply_pose(V: np.ndarray, delta: np.ndarray, joints: np.ndarray, model: PoseModel) -> np.ndarray:
    """Vertices after rotating each subtree about its joint (deepest first) and translating.

    Deepest first composes the rotations the way the linearisation assumes:
    a parent's rotation carries its already-rotated children along.
    """
    rot = delta[:3 * len(model.rotating)].reshape(-1, 3)
    turn = np.tile(np.eye(3), (len(model.parent), 1, 1))
    turn[model.rotating] = Rotation.from_rotvec(rot).as_matrix()
    # Each part's composite motion x -> R x + t, its own rotation about its joint first, then its
    # parent's (parents come first in model.order, so theirs is already composed).
    R = np.zeros_like(turn)
    t = np.zeros((len(model.parent), 3))
    for p in model.order:
        own_t = joints[p] - turn[p] @ joints[p]
        q = model.parent[p]
        if q < 0:
            R[p], t[p] = turn[p], own_t
        else:
            R[p], t[p] = R[q] @ turn[p], R[q] @ own_t + t[q]
    V = _moved_by_part(np.ascontiguousarray(V, dtype=np.float64), model.labels, R, t)
    if model.translate:
        V += delta[-3:]
    return V


@numba.njit((float64[:, ::1], int64[::1], float64[:, :, ::1], float64[:, ::1]), cache=True)
def _moved_by_part(V, labels, R, t):
    """(n, 3) R_p v + t_p for every vertex v (n, 3) of part p = labels[v]: the (n, 3, 3) gather of R that numpy's
    einsum needs, without it."""
    out = np.empty_like(V)
    for i in range(len(V)):
        p = labels[i]
        for a in range(3):
            out[i, a] = R[p, a, 0] * V[i, 0] + R[p, a, 1] * V[i, 1] + R[p, a, 2] * V[i, 2] + t[p, a]
    return out
