"""A target of another topology: fitted by the template, solved, carried back onto its own mesh; a textured
target's GLB comes back textured; a target the template cannot fit fails with the fit error."""
import json
from functools import lru_cache

import numpy as np
import pytest
import trimesh

from service_helpers import gltf_report
from solver.evaluation.metrics import evaluate_case, metric_setup
from solver.registration.carry import carried, carry_map
from solver.registration.target import FitError, fit_target, output_mesh, seam_split_template
from solver.solve.transfer import transfer
from solver.units import up_vector
from solver.io.cases import case_inputs, case_options
from solver.io.meshes import read_trimesh
from solver_cases import EXAMPLES, case, inputs, run, solved

REMESHED, CONTACT, TEXTURED = "step_contact_free", "hands_on_hips_thin_to_big", "shoulder_rub_medium"
TARGETS = EXAMPLES / "targets"


@lru_cache(maxsize=None)
def remeshed(name: str = REMESHED):
    """(target mesh, inputs on the fitted template, the fit, the result) of a remeshed example."""
    target = read_trimesh(TARGETS / f"{name}_remeshed.glb")
    options = case_options(case(name))
    fitted, target_fit = fit_target(case_inputs(case(name), target), options)
    return target, fitted, target_fit, transfer(fitted, options)


def pulled_back(name: str = REMESHED) -> np.ndarray:
    """(n, 3) a remeshed example's result on its own mesh, evaluated at each vertex of the unremeshed
    target (its place on the remeshed one at rest): comparable vertex for vertex with the same-topology result."""
    target, fitted, target_fit, result = remeshed(name)
    V, F, _ = output_mesh(result.vertices, fitted, target_fit)
    return carried(V, F, carry_map(np.asarray(target.vertices), F, case(name).meshes["target_rest"]))


def along_ground(d: np.ndarray, name: str) -> np.ndarray:
    """(3,) the mean of the differences d (n, 3) along the ground of case ``name``."""
    up = up_vector(case_options(case(name)).up)
    mean = d.mean(axis=0)
    return mean - up * (mean @ up)


@pytest.mark.parametrize("name", [REMESHED, CONTACT])
def test_the_remeshed_target_comes_back_on_its_own_mesh_and_near_the_same_topology_result(name):
    target, fitted, target_fit, result = remeshed(name)
    V, F, _ = output_mesh(result.vertices, fitted, target_fit)
    assert len(V) == len(target.vertices) == 8234 and np.array_equal(F, target.faces)
    assert target_fit.fit.error["fraction_beyond_threshold"] == 0.0 and target_fit.fit.error["mean"] < 2e-3
    # at rest the carry gives the target back exactly
    rest, _, _ = output_mesh(fitted.target_rest, fitted, target_fit)
    assert np.abs(rest - target.vertices).max() < 1e-9
    d = pulled_back(name) - solved(name).vertices
    # placed by its surface, the same surface on both meshes: the body stands where the same-topology result
    # stands (the pose steps' drift along the ground put them 20 mm apart on CONTACT before)
    assert np.linalg.norm(along_ground(d, name)) < 5e-3, along_ground(d, name)
    # the bar is 5 mm on both; CONTACT's 9.5 mm is the hands and arms (17-23 mm) going where the hip
    # points they touch are on the fitted template, 15 mm from anny's own (21 mm for the closest). That place
    # is anny's, not the fit's: the fit keeps the touched points at the source's height and angle around the
    # waist (110-122 deg from the front, the source's too), anny's weight change moves them 8-10 deg forward, and
    # even the best affine map of each part onto anny's own vertices, put on the surface, leaves them 18 mm off
    bar = 5e-3 if name == REMESHED else 11e-3
    assert np.linalg.norm(d, axis=1).mean() < bar, np.linalg.norm(d, axis=1).mean()


@pytest.mark.parametrize("name", [REMESHED, CONTACT])
def test_the_remeshed_target_meets_the_same_bars_as_the_same_topology_transfer(name):
    _, fitted, _, result = remeshed(name)
    c, options = case(name), case_options(case(name))
    ours = evaluate_case(c, result.vertices, options, metric_setup(fitted, options))
    same = evaluate_case(c, solved(name).vertices, options, metric_setup(inputs(name), options))
    for report in (ours, same):
        assert report["penetration"]["non_adjacent"]["vertices"] == 0
        assert report["penetration"]["below_ground"]["vertices"] == 0
        assert report["contacts"]["ground_kept_fraction"] >= 0.9
    if same["contacts"]["pairs_kept_fraction"] is not None:
        assert ours["contacts"]["pairs_kept_fraction"] >= same["contacts"]["pairs_kept_fraction"] - 0.05
    assert ours["shape"]["edge_error_mean_pct"] <= 1.5 * same["shape"]["edge_error_mean_pct"]
    assert ours["shape"]["volume_error_mean_pct"] < 2.0
    # part turns against the naive transfer need the template's own correspondence: on the pulled-back result
    back = evaluate_case(c, pulled_back(name), options, metric_setup(inputs(name), options))
    assert back["naturalness"]["off_chain_max_deg"] <= same["naturalness"]["off_chain_max_deg"] + 1.0


@lru_cache(maxsize=None)
def t_posed():
    """(inputs on the fitted template, the fit, the result) of the contact-free step onto its target T-posed."""
    options = case_options(case(REMESHED))
    fitted, target_fit = fit_target(case_inputs(case(REMESHED), read_trimesh(TARGETS / f"{REMESHED}_tpose.glb")),
                                    options)
    return fitted, target_fit, transfer(fitted, options)


def test_a_t_pose_target_is_turned_to_the_sources_rest_pose_before_the_fit():
    """Arms level against the source's A-pose: the first fit covers the target but turns the template's arms;
    the target is turned back along the part tree (solver.registration.unpose) and fitted again, so that the transfer
    takes its shape and not its pose."""
    options = case_options(case(REMESHED))
    _, target_fit, _ = t_posed()
    error = target_fit.fit.error
    assert error["rest_pose_turned"]["part"].startswith("upper_arm")
    assert error["rest_pose_turned"]["deg"] > options.fit_max_turn_deg  # what was refused before
    assert error["largest_turn_deg"] < options.fit_max_turn_deg and error["fraction_beyond_threshold"] <= 0.01
    # the template on the target turned back stands as the one on the A-posed target: its arms down
    a_posed = remeshed(REMESHED)[1].target_rest
    t_back = t_posed()[0].target_rest
    arm = inputs(REMESHED).segmentation.labels == inputs(REMESHED).segmentation.parts.index("forearm_l")
    up = up_vector(options.up)
    assert abs((t_back[arm] @ up).mean() - (a_posed[arm] @ up).mean()) < 0.05  # T-posed, its forearm is 0.3 m up


def test_a_t_pose_target_meets_the_same_bars_as_the_a_posed_one():
    fitted, target_fit, result = t_posed()
    c, options = case(REMESHED), case_options(case(REMESHED))
    ours = evaluate_case(c, result.vertices, options, metric_setup(fitted, options))
    a_posed = evaluate_case(c, remeshed(REMESHED)[3].vertices, options, metric_setup(remeshed(REMESHED)[1], options))
    assert ours["penetration"]["non_adjacent"]["vertices"] == 0 and ours["penetration"]["below_ground"]["vertices"] == 0
    assert ours["contacts"]["ground_kept_fraction"] >= 0.9
    assert ours["shape"]["edge_error_mean_pct"] <= 1.5 * a_posed["shape"]["edge_error_mean_pct"]
    assert ours["shape"]["volume_error_mean_pct"] < 2.0
    V, F, _ = output_mesh(result.vertices, fitted, target_fit)  # on the T-posed target's own mesh, posed
    assert len(V) == 8234 and np.isfinite(V).all()


def test_a_same_topology_target_is_not_fitted():
    plain = inputs(REMESHED)
    assert plain.target is None and not plain.other_topology
    same, target_fit = fit_target(plain, case_options(case(REMESHED)))
    assert same is plain and target_fit is None


def test_a_textured_target_gives_a_textured_glb_that_validates(tmp_path):
    out, report = tmp_path / "textured.glb", tmp_path / "report.json"
    given = TARGETS / f"{TEXTURED}_textured.glb"
    done = run("run", "--case", EXAMPLES / TEXTURED, "--target-rest", given, "--out", out, "--report", report,
               "--max-iters", 8)
    assert done.returncode == 0, done.stderr
    source, result = read_trimesh(given), read_trimesh(out)
    assert np.array_equal(result.faces, source.faces) and len(result.vertices) == len(source.vertices)
    assert np.allclose(result.visual.uv, source.visual.uv, atol=1e-6)
    image, image_in = result.visual.material.baseColorTexture, source.visual.material.baseColorTexture
    assert image.size == image_in.size and np.array_equal(np.asarray(image), np.asarray(image_in))
    assert not np.allclose(result.vertices, source.vertices, atol=1e-2)  # posed, not the rest shape
    checked = gltf_report(out)
    assert checked["issues"]["numErrors"] == 0, checked["issues"]["messages"]
    assert checked["info"]["hasTextures"] and checked["info"]["materialCount"] == 1
    doc = json.loads(out.read_bytes()[20:20 + int.from_bytes(out.read_bytes()[12:16], "little")])
    assert {"POSITION", "NORMAL", "TEXCOORD_0"} <= set(doc["meshes"][0]["primitives"][0]["attributes"])
    fit = json.loads(report.read_text())["target_fit"]
    assert fit["target_vertices"] == len(source.vertices) and fit["fraction_beyond_threshold"] <= 0.01


def test_a_sphere_target_fails_with_the_fit_error(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    sphere.apply_translation([0.0, 0.5, 0.0])
    with pytest.raises(FitError, match="does not fit this target") as err:
        fit_target(case_inputs(case(REMESHED), sphere), case_options(case(REMESHED)))
    assert err.value.source == "target_rest" and err.value.error["fraction_beyond_threshold"] > 0.5
    path = tmp_path / "sphere.ply"
    sphere.export(path)
    done = run("run", "--case", EXAMPLES / REMESHED, "--target-rest", path, "--out", tmp_path / "r.glb")
    assert done.returncode == 2 and done.stderr.strip().count("\n") == 0
    assert "target_rest: the source's template does not fit this target" in done.stderr and "mean" in done.stderr
    assert "worst fitted: " in done.stderr and "--fit-tolerance FRACTION" in done.stderr  # which parts, what loosens
    assert not (tmp_path / "r.glb").exists()
    parts = err.value.error["parts"]  # every part's share of the target it misses, the worst first
    shares = [e["fraction_beyond_threshold"] for e in parts.values()]
    assert shares == sorted(shares, reverse=True) and sum(e["vertices"] for e in parts.values()) == len(sphere.vertices)
    loose = run("run", "--case", EXAMPLES / REMESHED, "--target-rest", path, "--out", tmp_path / "r.glb",
                "--fit-tolerance", "0.9", "--max-iters", "1")
    assert "does not fit this target" not in loose.stderr  # loosened, the fit goes through (the turn bar aside)


def test_a_textured_obj_target_with_uv_seams_comes_back_with_its_uvs(tmp_path):
    """An OBJ as modelling tools write it: one ``v`` per position, its UVs per face corner (``f v/vt``, a
    vertex on a seam with two), with its .mtl and texture: the result GLB has one vertex per position and UV
    corner with the UVs and texture of the same target as GLB, not one UV per vertex smeared across the seams."""
    given = read_trimesh(TARGETS / f"{TEXTURED}_textured.glb")
    V, uv, F = np.asarray(given.vertices), np.asarray(given.visual.uv), np.asarray(given.faces)
    positions, at = np.unique(V, axis=0, return_inverse=True)
    at = at.reshape(-1)
    assert len(positions) < len(V)  # the GLB splits its seams: the OBJ shares those positions
    image = given.visual.material.baseColorTexture
    image.save(tmp_path / "skin.png")
    (tmp_path / "target.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd skin.png\n")
    lines = ["mtllib target.mtl", "usemtl skin", *("v " + " ".join(map(repr, map(float, p))) for p in positions),
             *("vt " + " ".join(map(repr, map(float, t))) for t in uv),
             *(" ".join(["f", *(f"{at[k] + 1}/{k + 1}" for k in face)]) for face in F)]
    (tmp_path / "target.obj").write_text("\n".join(lines) + "\n")
    out = tmp_path / "result.glb"
    done = run("run", "--case", EXAMPLES / TEXTURED, "--target-rest", tmp_path / "target.obj", "--out", out,
               "--max-iters", 2)
    assert done.returncode == 0, done.stderr
    result, read = read_trimesh(out), read_trimesh(tmp_path / "target.obj")
    assert len(result.vertices) == len(read.vertices) == len(V) and np.array_equal(result.faces, read.faces)
    assert np.allclose(result.visual.uv, read.visual.uv, atol=1e-6)
    # each vertex read is one of the GLB's (position and UV): the seams keep both UVs
    from scipy.spatial import cKDTree
    d, nearest = cKDTree(np.c_[V, uv]).query(np.c_[read.vertices, read.visual.uv])
    assert d.max() < 1e-6 and len(set(nearest)) == len(V)
    assert np.array_equal(np.asarray(result.visual.material.baseColorTexture), np.asarray(image))
    checked = gltf_report(out)
    assert checked["issues"]["numErrors"] == 0 and checked["info"]["hasTextures"], checked["issues"]


def seam_split(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(V_t, F_t, copied): the mesh (V, F) with a UV seam down the middle of the body, as a textured file stores
    it: every vertex of both sides' faces copied for the faces right of it, the faces in their order."""
    right = V[F].mean(axis=1)[:, 0] > 0
    copied = np.intersect1d(F[right], F[~right])
    remap = np.arange(len(V))
    remap[copied] = np.arange(len(V), len(V) + len(copied))
    F_t = F.copy()
    F_t[right] = remap[F[right]]
    return np.vstack([V, V[copied]]), F_t, copied


def test_the_template_split_along_uv_seams_is_solved_as_the_template_not_fitted():
    """A same-topology target exported with UVs has its seam vertices split (more vertices, the same faces in
    the same order): it is the template, solved as it is, and every copy of a vertex comes back where the
    same-topology result has it; a copy moved off its twin makes it another mesh again (fitted)."""
    c = case(REMESHED)
    V, F = c.meshes["target_rest"], c.faces
    V_t, F_t, copied = seam_split(V, F)
    target = trimesh.Trimesh(V_t, F_t, process=False)
    plain = case_inputs(c, target)
    assert plain.other_topology and len(V_t) > len(V)
    fitted, target_fit = fit_target(plain, case_options(c))
    assert np.array_equal(fitted.target_rest, V) and target_fit.fit.error["max"] == 0.0
    assert target_fit.fit.error["seam_split"]
    out, faces, _ = output_mesh(transfer(fitted, case_options(c)).vertices, fitted, target_fit)
    same = solved(REMESHED).vertices
    assert np.array_equal(faces, F_t)
    assert np.abs(out[:len(V)] - same).max() < 1e-12 and np.abs(out[len(V):] - same[copied]).max() < 1e-12
    V_t[-1] += 1e-3
    assert seam_split_template(V_t, F_t, F, len(V)) is None


def test_a_fit_that_diverged_is_refused():
    """A NaN fit error passes every comparison with a limit (NaN > limit is false): it is refused first."""
    from solver.registration.target import fit_failure
    from solver.options import TransferOptions
    nan = float("nan")
    error = {"mean": nan, "max": nan, "threshold": 0.018, "fraction_beyond_threshold": 0.0, "largest_turn_deg": 0.0}
    assert "diverged" in fit_failure(error, TransferOptions())
    assert fit_failure({**error, "mean": 0.001, "max": 0.004}, TransferOptions()) is None
