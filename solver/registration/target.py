"""A target of another topology than the source's: fit the template to it, refuse a failed fit, carry the
result back onto the target's own mesh.

The solver runs on the source's template fitted to the target
(solver.registration.template_fit), exactly as for a same-topology target; the result
then goes onto the target's own vertices (solver.registration.carry), so it comes back
with the target's vertex count, faces and visual (UVs, material, texture).
"""
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from solver.errors import InputError
from solver.registration.carry import CarryMap, carried, carry_map
from solver.terms.pieces import mesh_pieces, piece_joints, place_together
from solver.registration.template_fit import TemplateFit, fit_template, part_fit_errors, part_turns
from solver.io.transfer_inputs import TransferInputs
from solver.units import up_vector
from solver.registration.unpose import unposed_target

# a target in another rest pose is turned to the source's and fitted again until no part turns more than
# fit_max_turn_deg, at most this often (one round on a T-pose; a second turned the hands by what the fit left
# in the fingers and fitted them worse, 0.1 % -> 1.1 % of the target missed)
UNPOSE_ROUNDS = 2
from solver.options import TransferOptions


class FitError(InputError):
    """The template could not be fitted to the target: ``error`` holds the fit's figures (fit_error, and the
    largest part turn: largest_turn_deg, turned_part)."""

    def __init__(self, reason: str, error: dict):
        self.error = error
        super().__init__("target_rest", reason)


@dataclass
class TargetFit:
    """The template fitted to a target of its own topology and where the target's vertices sit on it."""
    fit: TemplateFit
    where: CarryMap
    faces: np.ndarray  # (l, 3) the target's own faces
    rest: np.ndarray | None = None  # (k, 3) the target's own vertices, where its rigid pieces' shapes are
    pieces: tuple = ()  # the target's own rigid pieces (solver.terms.pieces.mesh_pieces), kept rigid when carried
    joints: tuple = ()  # where those pieces are held together (solver.terms.pieces.piece_joints)

    def report(self) -> dict:
        """JSON-ready: the fit error (input units), the largest part turn (degrees, and which part), the fit's
        time, and both vertex counts."""
        return {**self.fit.error, "seconds": self.fit.seconds, "template_vertices": int(len(self.fit.vertices))}


def fit_failure(error: dict, options: TransferOptions) -> str | None:
    """Why a fit with ``error`` (fit_error's figures and the largest part turn) is refused under ``options``,
    or None."""
    figures = (f"mean {error['mean']:.4g}, max {error['max']:.4g}, {error['fraction_beyond_threshold']:.1%} "
               f"farther than {error['threshold']:.4g}")
    if not np.isfinite([error["mean"], error["max"], error["fraction_beyond_threshold"]]).all():
        # a NaN passes every comparison with a limit, so it is refused before them
        return f"the template's fit to this target diverged ({figures}): no result can be carried onto it"
    if error["fraction_beyond_threshold"] > options.fit_max_fraction:
        worst = [f"{p} {e['fraction_beyond_threshold']:.0%} of {e['vertices']}"
                 for p, e in list(error.get("parts", {}).items())[:3] if e["fraction_beyond_threshold"] > 0]
        return (f"the source's template does not fit this target: {error['fraction_beyond_threshold']:.1%} of its "
                f"vertices are farther than {error['threshold']:.4g} ({options.fit_threshold_ratio:g} of its "
                f"height) from the fitted template, over fit_max_fraction {options.fit_max_fraction:g} (mean "
                f"{error['mean']:.4g}, max {error['max']:.4g}"
                + (f"; worst fitted: {', '.join(worst)}" if worst else "")
                + "; the fit needs a roughly human target in the source's rest pose and up axis; loosen it with "
                  "--fit-tolerance FRACTION or the options' fit_max_fraction)")
    if error["largest_turn_deg"] > options.fit_max_turn_deg:
        return (f"the target's rest pose is not the source's: the template fitted to it turns its "
                f"{error['turned_part']} {error['largest_turn_deg']:.0f} degrees from the source's rest pose "
                f"(relative to its parent), over fit_max_turn_deg {options.fit_max_turn_deg:g}; the transfer "
                f"would keep that turn in the result (a T-pose target against an A-pose source: give the target "
                f"in the source's rest pose; fit error {figures})")
    return None


def seam_split_template(V_t: np.ndarray, F_t: np.ndarray, F: np.ndarray, n: int) -> np.ndarray | None:
    """(k,) the template vertex of each target vertex when the target (V_t (k, 3), F_t) is the template's mesh
    (F (m, 3), n vertices) with vertices split along UV seams, as a textured OBJ or glTF stores it: the same
    faces in the same order, every copy of a vertex where the others are (1e-9 of the size); else None."""
    if F_t.shape != F.shape or len(V_t) < n:
        return None
    of = np.full(len(V_t), -1, np.int64)
    of[F_t.ravel()] = F.ravel()
    if (of < 0).any() or not np.array_equal(of[F_t], F) or len(np.unique(of)) != n:
        return None
    _, first = np.unique(of, return_index=True)  # one copy of each template vertex
    size = float(np.ptp(V_t, axis=0).max())
    return of if np.abs(V_t - V_t[first[of]]).max() <= 1e-9 * size else None


def seam_split_fit(V_t: np.ndarray, F_t: np.ndarray, of: np.ndarray, n: int, threshold: float) -> TargetFit:
    """The exact TargetFit of a seam-split template (seam_split_template's ``of`` (k,)): the template's vertices
    are the target's, each target vertex sits on a corner of the face it has there, the fit error is 0."""
    vertices = np.zeros((n, 3))
    vertices[of] = V_t
    _, flat = np.unique(F_t.ravel(), return_index=True)  # a face corner of each target vertex
    face, corner = np.divmod(flat, 3)
    error = {"mean": 0.0, "max": 0.0, "threshold": float(threshold), "fraction_beyond_threshold": 0.0,
             "target_vertices": int(len(V_t)), "largest_turn_deg": 0.0, "turned_part": None, "seam_split": True}
    return TargetFit(TemplateFit(vertices, error, 0.0),
                     CarryMap(face, np.eye(3)[corner], np.zeros((len(V_t), 3))), F_t)


def fit_target(inputs: TransferInputs, options: TransferOptions,
               check: Callable[[], None] | None = None) -> tuple[TransferInputs, TargetFit | None]:
    """(inputs on the template, the fit or None): for a target of another topology, the template fitted to it
    as target_rest (FitError if it does not fit); other inputs come back as they are. ``check``: see
    solver.registration.template_fit.fit_template."""
    if not inputs.other_topology:
        return inputs, None
    V_t = np.asarray(inputs.target.vertices, np.float64)
    F_t = np.asarray(inputs.target.faces, np.int64)
    n = len(inputs.source_rest)
    of = seam_split_template(V_t, F_t, inputs.faces, n)
    if of is not None:  # the template's own mesh split along UV seams: no fit, its vertices are the target's
        height = float(np.ptp(V_t @ up_vector(options.up)))
        target_fit = seam_split_fit(V_t, F_t, of, n, options.fit_threshold_ratio * height)
        return replace(inputs, target_rest=target_fit.fit.vertices), target_fit
    fit = fit_template(inputs.source_rest, inputs.faces, V_t, F_t, up_vector(options.up), options.fit_threshold_ratio,
                       check)
    seg = inputs.segmentation
    parent = np.asarray(seg.parent)
    turns = part_turns(inputs.source_rest, fit.vertices, seg.labels, parent)
    error = {**fit.error, "parts": part_fit_errors(fit.vertices, inputs.faces, V_t, seg.labels, seg.parts,
                                                   fit.error["threshold"])}
    where = carry_map(fit.vertices, inputs.faces, V_t)
    if turns.max() > options.fit_max_turn_deg:  # another rest pose: the target turned to the source's, fitted again
        error["rest_pose_turned"] = {"part": seg.parts[int(np.argmax(turns))], "deg": float(turns.max())}
        seconds = fit.seconds
        for _ in range(UNPOSE_ROUNDS):  # each fit from scratch: one from the first fit kept its hands' turn
            V_t = unposed_target(V_t, fit.vertices, inputs.source_rest, inputs.faces, seg, where.face, where.bary)
            fit = fit_template(inputs.source_rest, inputs.faces, V_t, F_t, up_vector(options.up),
                               options.fit_threshold_ratio, check)
            seconds += fit.seconds
            fit = replace(fit, seconds=seconds)  # every fit's time
            where = carry_map(fit.vertices, inputs.faces, V_t)
            turns = part_turns(inputs.source_rest, fit.vertices, seg.labels, parent)
            if turns.max() <= options.fit_max_turn_deg:
                break
        error = {**fit.error, "parts": part_fit_errors(fit.vertices, inputs.faces, V_t, seg.labels, seg.parts,
                                                       fit.error["threshold"]),
                 "rest_pose_turned": error["rest_pose_turned"]}
    fit = replace(fit, error={**error, "largest_turn_deg": float(turns.max()),
                              "turned_part": seg.parts[int(np.argmax(turns))]})
    reason = fit_failure(fit.error, options)
    if reason is not None:
        raise FitError(reason, fit.error)
    return replace(inputs, target_rest=fit.vertices), TargetFit(fit, where, F_t, *own_pieces(inputs, where))


def own_pieces(inputs: TransferInputs, where: CarryMap) -> tuple[np.ndarray, tuple, tuple]:
    """(the target mesh's vertices (k, 3), its rigid pieces, where they are held together): what TargetFit keeps
    rigid when it carries a result onto them (armour on the target that the source's template does not have, a
    robot's shells and ball joints). Each target vertex is in the part of the template corner ``where`` puts it
    nearest: a target made only of pieces has no skin (solver.terms.pieces.rigid_pieces). Only such a target's
    pieces are held together: on a skin the pieces (eyes, teeth, armour) each follow the skin they sit on, and two
    eyes are no joint."""
    V, F = np.asarray(inputs.target.vertices, np.float64), np.asarray(inputs.target.faces, np.int64)
    labels = np.asarray(inputs.segmentation.labels)[inputs.faces[where.face, np.argmax(where.bary, axis=1)]]
    pieces = mesh_pieces(V, F, labels)
    skinless = sum(len(p) for p in pieces) == len(np.unique(F))
    return V, pieces, piece_joints(V, pieces) if skinless else ()


def output_mesh(vertices: np.ndarray, inputs: TransferInputs, target_fit: TargetFit | None):
    """(V, F, visual) of the result to write: a result ``vertices`` (n, 3) on the template carried onto the
    target's own mesh for a fitted target, with the target's visual (None if it has none)."""
    visual = None if inputs.target is None else inputs.target.visual
    if target_fit is None:
        return vertices, inputs.faces, visual
    V = carried(vertices, inputs.faces, target_fit.where)
    if target_fit.pieces:
        # the target's own pieces kept to their shape, at their best fit to the carried points, held together: a
        # piece in a gap of the template's surface (a robot's ball joint, inside the skin the template stretches
        # over its joints) is carried from faces of the parts around it far off their surface, and on its own
        # went 9.9 mm off the shell it turns with as the knee and elbow bent
        V = place_together(V, target_fit.rest, target_fit.pieces, target_fit.joints)
    return V, target_fit.faces, visual


def carried_ids(ids, target_fit: TargetFit, faces: np.ndarray) -> list[int]:
    """The target vertices whose place on the template (the corner of its face it is nearest) is one of the
    template vertices ``ids``: a per-vertex flag of the result carried onto the target's mesh."""
    nearest = faces[target_fit.where.face, np.argmax(target_fit.where.bary, axis=1)]
    return [int(i) for i in np.flatnonzero(np.isin(nearest, np.asarray(ids, np.int64)))]


def output_frames(frames: np.ndarray, inputs: TransferInputs, target_fit: TargetFit | None):
    """(frames, F, visual) of a sequence result to write: result ``frames`` (f, n, 3) on the template, each
    carried onto the target's own mesh for a fitted target (output_mesh per frame), and the target's visual."""
    if target_fit is None:
        return frames, *output_mesh(frames[0], inputs, None)[1:]
    carried_frames = np.stack([output_mesh(V, inputs, target_fit)[0] for V in frames])
    return carried_frames, target_fit.faces, output_mesh(frames[0], inputs, target_fit)[2]
