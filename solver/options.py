"""Solver options and the two presets.

Lengths that are options are ratios of the character's height (the extent of
``source_rest`` along the up axis), so no option depends on the mesh units.
"""
from typing import Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator

UpAxis = Literal["x", "y", "z", "-x", "-y", "-z"]
PresetName = Literal["default", "paper"]



MAX_SNAPSHOTS = 32  # a 300-entry list wrote 145 MB of snapshots for one job

# what made a contact group: the pose, the two bodies' shapes (already touching at rest), or the ground
ContactKind = Literal["pose", "morphology", "ground"]


class ContactChoice(BaseModel):
    """Contact groups (solver.terms.contact_groups) to drop or keep, by id ("belly~hand_l:0") or part pair
    ("belly~hand_l", "foot_l~ground")."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    drop: list[str] = Field(default_factory=list, max_length=1000, description="Groups not held.")
    keep: list[str] = Field(default_factory=list, max_length=1000,
                            description="Groups held, morphology ones included.")


class TransferOptions(BaseModel):
    """Every knob of the solver, with the ``default`` preset's values."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    preset: PresetName = Field("default", description="Preset these values started from.")
    epsilon: float = Field(0.3, gt=0, le=1, description="Vertex step size ε of the shape+volume step.")
    shape_term: Literal["laplacian", "arap"] = Field(
        "arap",
        description="'laplacian': the paper's local-frame Laplacian offsets (Wuhrer et al. 2012) with explicit "
                    "steps; 'arap': as-rigid-as-possible to target_rest, a local-global step factorised once.")
    arap_proximal: float = Field(
        0.001, gt=0, description="Proximal weight α of the 'arap' step (smaller: bigger steps).")
    shape_contacts: bool = Field(
        True,
        description="The 'arap' global solve also holds the contact pairs (their attraction, as in the total "
                    "energy), so the shape step does not carry a touching hand off what it touches; the rigid pose "
                    "step alone keeps them otherwise (the paper; the 'laplacian' term always).")
    vertex_substeps: int = Field(
        1, ge=1, le=20, description="Shape+volume steps per pose step (the paper: 1); each recomputes the frames.")
    start: Literal["auto", "source_pose", "deformation_transfer"] = Field(
        "auto",
        description="Where the iteration starts: 'source_pose' (the paper); 'deformation_transfer' (the pose "
                    "transferred onto the target, Sumner & Popović 2004); 'auto': deformation transfer when the "
                    "source pose has no contact between parts (it carries the target's own rest-pose limb "
                    "directions), the source pose otherwise (its contacts are what must be kept).")
    gamma_shape: float = Field(1.0, ge=0, description="Weight γ_shape of the shape term.")
    gamma_volume: float = Field(1.0, ge=0, description="Weight γ_vol of the volume term.")
    gamma_contact: float = Field(1.0, ge=0, description="Weight γ_C of the contact term.")
    gamma_repulsion: float = Field(1.0, ge=0, description="γ_r: part-part penetration weight.")
    gamma_ground_repulsion: float = Field(0.1, ge=0, description="γ_rg: below-ground weight.")
    gamma_attraction: float = Field(1.0, ge=0, description="γ_a: kept-contact weight.")
    gamma_ground_attraction: float = Field(0.1, ge=0, description="γ_ag: ground-contact weight.")
    contact_threshold_ratio: float = Field(
        0.005, gt=0, le=0.1,
        description="Contact threshold t as a fraction of the character's height (0.005 ≈ 9 mm at 1.75 m).")
    morphology_contacts: Literal["drop", "keep"] = Field(
        "drop",
        description="'drop': a source contact that comes from the body's shape, not the pose, is not held: its "
                    "vertex is already within t of the same part in source_rest (a heavy body's inner thighs), or "
                    "it is a girth contact (the target's surfaces there lie half the rest gap the pose closed or "
                    "more further in: a heavy body's standing thighs onto a thin target); 'keep': held like the "
                    "others (the paper).")
    min_contact_vertices: int = Field(
        5, ge=1, le=1000,
        description="A part pair's pose contacts with fewer vertices than this in all are a graze (an arm hanging "
                    "1 cm from the belly comes within t by a vertex or two) and are not held unless kept by name "
                    "(the paper: 1, every contact held).")
    contacts: ContactChoice = Field(
        default_factory=ContactChoice, description="Contact groups to drop or keep beyond the defaults.")
    adjacent_contacts: bool = Field(
        False, description="Also hold contacts between adjacent parts beyond the seam margin (the paper does); "
                           "by default they count as folds of the joint, whose extent follows the body's shape.")
    seam_margin_ratio: float = Field(
        0.03, ge=0, le=0.2,
        description="Vertices within this fraction of the height of the seam they share with an adjacent "
                    "part are neither penetrations of nor contacts with that part (bent knees, elbows).")
    max_iterations: int = Field(22, ge=1, le=5000, description="Iteration cap.")
    min_iterations: int = Field(10, ge=1, description="Never stop before this many iterations.")
    restart_max_iterations: int = Field(
        6, ge=1, le=5000,
        description="Iteration cap of a re-solve started from an earlier result of the same inputs (after an edit "
                    "of the contacts held): it starts near its answer.")
    restart_min_iterations: int = Field(3, ge=1, description="min_iterations of such a re-solve.")
    restart_final_pose_steps: int = Field(1, ge=0, le=50, description="final_pose_steps of such a re-solve.")
    tolerance: float = Field(
        2e-3, gt=0, description="Stop when the total energy's relative change stays below this.")
    motion_tolerance_ratio: float = Field(
        5e-4, ge=0,
        description="Also stop when no vertex moved more than this fraction of the height in an iteration "
                    "(5e-4 ≈ 0.9 mm at 1.75 m, a tenth of the contact threshold), `patience` times in a row; "
                    "0: only the energy test.")
    chebyshev_rho: float = Field(
        0.85, ge=0, lt=1,
        description="Chebyshev acceleration of a cold solve (Wang 2015): the estimated spectral radius ρ of the "
                    "iteration, each iterate extrapolated from the one two before with the Chebyshev weights of ρ "
                    "(a lower edge error in 22 iterations than in 30 plain ones); an iteration that raised the "
                    "energy restarts the weights from a plain step; 0: plain iterations (the paper). A warm solve "
                    "(a re-solve, an animation frame) takes plain iterations: it starts near its answer.")
    chebyshev_start: int = Field(
        3, ge=1, description="First iteration extrapolated: the first steps move the whole body.")
    patience: int = Field(3, ge=1, description="Consecutive calm iterations (energy or motion) needed to stop.")
    shape_offsets: Literal["target", "delta"] = Field(
        "delta",
        description="'target': the target's own local shape and part volumes (the paper). 'delta': the "
                    "target's rest-shape difference added to the pose (Laplacian ω_pose + ω_target − ω_source; "
                    "ARAP spokes e_target + R_iᵀe_pose − e_rest; volumes scaled by the pose's own change), "
                    "which keeps the pose's non-rigid deformation and is exact with the source as target.")
    volume_targets: Literal["target", "delta"] = Field(
        "target",
        description="'target': each part holds the target's rest volume (the paper). 'delta': the target's "
                    "rest volume scaled by the part's own volume change in the source pose (exact identity).")
    inside_test: Literal["winding", "ray"] = Field(
        "winding", description="'winding': libigl fast winding numbers; 'ray': the paper's ray parity.")
    inside_refresh: int = Field(
        50, ge=1, le=50,
        description="Most iterations between two searches of the pairs within inside_margin_ratio of a part, the "
                    "only ones tested in between; a search is also due once two vertices have moved half the "
                    "margin apart since the last (1: every pair every iteration, the paper).")
    inside_margin_ratio: float = Field(
        0.02, gt=0, le=0.5, description="Distance, as a fraction of the height, that makes a pair 'near'.")
    pose_step: Literal["gauss-newton", "gradient"] = Field(
        "gauss-newton",
        description="'gradient': the paper's one gradient-descent step on the rotations; "
                    "'gauss-newton': a damped Gauss-Newton step on the same energy.")
    pose_learning_rate: float = Field(
        0.01, gt=0, description="Gradient step on the rotations ('gradient' pose step), in height-normalised units.")
    pose_damping: float = Field(
        0.1, gt=0, description="Levenberg damping of the 'gauss-newton' pose step, relative to how much of the "
                                "body each rotation moves.")
    pose_max_angle: float = Field(
        0.05, gt=0, le=0.5, description="Largest rotation of a part in one pose step, radians.")
    pose_adaptive_bounds: bool = Field(
        True, description="Halve a part's rotation bound when its pose step reverses the previous one (chattering "
                          "against a contact), doubling it back to pose_max_angle while it keeps its direction.")
    pose_prior: float = Field(
        3.0, ge=0,
        description="Weight of the pull of every joint back to its turn in source_pose (relative to its parent; "
                    "in the world for a part a contact chain carries but does not need), as dear as the mean "
                    "squared displacement the turn causes to the parts on no contact chain (solver.solve.pose."
                    "prior_metric), against the contact energy; 0: none (the paper).")
    pose_prior_contact_joints: float = Field(
        0.0, ge=0, le=1,
        description="Fraction of pose_prior that the displacement of the contact chains' own parts costs too; 0: a "
                    "chain turns freely to meet its contacts, and only what it carries along (the head on a "
                    "turning chest) holds it back.")
    pose_free_turns: float = Field(
        0.05, ge=0,
        description="How little a contact chain joint's turn must move what holds the chain (its held pairs, its "
                    "repulsions), against the mean squared displacement it causes to the body, for pose_prior to "
                    "hold it to the source's turn: in full well below this ratio, half at it, fading above "
                    "(solver.solve.pose.free_turn_prior: the elbow's swing about a held hand's line to the "
                    "shoulder); 0: only the step's damping holds such turns.")
    pose_translation_damping: float = Field(
        0.0, ge=0,
        description="Levenberg damping of the root translation, relative to the rotations' (by the displacement "
                    "it causes: every vertex by the shift); 0: undamped, so that a floating foot is brought down "
                    "by moving the body rather than by bending a leg.")
    pin_slack: float = Field(
        0.2, ge=0, le=1,
        description="Distance a pinned ground contact of an animation may move from its pin freely, as a fraction "
                    "of the contact threshold t (the paper: 1, t itself, in which a planted foot slid by up to t).")
    pose_max_shift: float = Field(
        0.02, gt=0, le=0.1, description="Largest root translation in one pose step, in character heights.")
    final_pose_steps: int = Field(
        3, ge=0, le=50, description="Pose steps with the shape held after the last iteration (the paper: 0).")
    resolve_penetrations: bool = Field(
        True, description="After the iteration, move every vertex still inside another part or below the ground "
                          "just outside it, its neighbourhood (2t) following smoothly (the paper: off).")
    root_rotation: bool = Field(
        True, description="Let the root part rotate about its centroid (the paper does); in a pose with contacts "
                          "pose_prior holds it to the source's orientation, without which it can lean the body.")
    root_translation: bool = Field(
        True, description="Let the whole body translate so the feet can stay on the ground when heights differ.")
    fit_threshold_ratio: float = Field(
        0.01, gt=0, le=0.2,
        description="A target of another topology than the source's (solver.registration.template_fit): the distance, in "
                    "target heights, beyond which a target vertex counts as not fitted by the template.")
    fit_max_fraction: float = Field(
        0.01, ge=0, le=1,
        description="The most of such a target's vertices that may lie beyond fit_threshold_ratio; more fails the "
                    "transfer with the fit error (the target is not a roughly human A-pose like the source's).")
    fit_max_turn_deg: float = Field(
        15.0, gt=0, le=180,
        description="The most any part of the template fitted to such a target may turn from the source's rest "
                    "pose, relative to its parent, in degrees; more fails the transfer: the target's rest pose is "
                    "not the source's (a T-pose against an A-pose), and the result would keep that turn.")
    up: UpAxis = Field("y", description="Up axis; the ground is orthogonal to it.")
    ground: Union[Literal["auto", "none"], float] = Field(
        "auto", description="'auto': lowest point of source_pose; 'none': no ground; a number: the height.")
    snapshot_iterations: list[int] = Field(
        default_factory=list, max_length=MAX_SNAPSHOTS,
        description=f"Iterations at which to keep a copy of the vertices (at most {MAX_SNAPSHOTS}: each is a "
                    "mesh-sized file of the job's).")

    @field_validator("ground", mode="before")
    @classmethod
    def _ground(cls, value):
        if isinstance(value, str) and value not in ("auto", "none"):
            try:
                return float(value)
            except ValueError:
                raise ValueError("ground must be 'auto', 'none' or a height") from None
        return value


PRESETS: dict[str, dict] = {
    "default": {},
    # As close to the paper's text as it allows: explicit steps with ε = 0.3 and
    # unit weights, 500 iterations cap, ray parity, plain gradient on Θ,
    # the root rotating about its centroid and the paper's own shape offsets.
    "paper": dict(max_iterations=500, min_iterations=20, tolerance=1e-6, motion_tolerance_ratio=0.0, patience=5,
                  shape_term="laplacian",
                  start="source_pose", shape_offsets="target", inside_test="ray", pose_step="gradient",
                  pose_max_angle=0.01, adjacent_contacts=True, inside_refresh=1,
                  final_pose_steps=0, resolve_penetrations=False, morphology_contacts="keep",
                  min_contact_vertices=1,
                  pose_adaptive_bounds=False, pose_prior=0.0, pin_slack=1.0, shape_contacts=False,
                  chebyshev_rho=0.0),
}


def preset_options(name: str = "default", **overrides) -> TransferOptions:
    """Options of preset ``name`` with ``overrides`` applied (validated)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset '{name}' (use one of {', '.join(PRESETS)})")
    values = {**PRESETS[name], **{k: v for k, v in overrides.items() if v is not None}, "preset": name}
    return TransferOptions(**values)
