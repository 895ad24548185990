"""Targets of another topology: the template fit's time and error, the whole transfer's time, and how far the
result is from the same-topology transfer of the unremeshed target.

    python -m bench.registration [--repeats 3] [--render docs/bench/topology.png]

For each bundled target of examples/targets/ (tools/make_targets.py) and the case whose target it was made
from: the same-topology transfer of the case (the baseline, in the same run), then the fit
(solver.registration.target.fit_target) and the transfer on the fitted template, carried back onto the target's mesh.
Times are medians of ``--repeats`` runs (the machine has 2 cores shared with other work: noisy). *pulled
back*: the result on the target's mesh evaluated at the unremeshed target's vertices (each at its closest
place on the remeshed target at rest, solver.registration.carry) against the same-topology result, mm; *ground
offset*: the mean of that difference along the ground; *placed*: the distance with it removed. Then each
target the fit must refuse (REFUSED: a T-pose) with the fit's time and the FitError's reason.
"""
import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from solver.evaluation.metrics import measure, metric_setup
from solver.registration.carry import carried, carry_map
from solver.registration.target import FitError, fit_target, output_mesh
from solver.solve.transfer import transfer
from solver.io.cases import case_inputs, case_options, load_case
from solver.io.meshes import read_trimesh

ROOT = Path(__file__).resolve().parents[1]
# each bundled target and the case whose target body it is (tools/make_targets.py)
TARGETS = {f"{case}_{kind}.glb": case for case, kind in (("step_contact_free", "remeshed"),
                                                           ("hands_on_hips_thin_to_big", "remeshed"),
                                                           ("shoulder_rub_medium", "textured"))}
# targets the fit must refuse, and the case each was made from: a T-pose against the A-pose source
REFUSED = {"step_contact_free_tpose.glb": "step_contact_free"}
MM = 1000.0


def pulled_back(vertices: np.ndarray, faces: np.ndarray, rest: np.ndarray, template_rest: np.ndarray) -> np.ndarray:
    """(n, 3) a result on a target mesh (vertices (k, 3), faces, its rest shape ``rest`` (k, 3)) evaluated at
    the points ``template_rest`` (n, 3) of the same body at rest."""
    return carried(vertices, faces, carry_map(rest, faces, template_rest))


def measure_target(name: str, case_name: str, repeats: int) -> dict:
    """Times (medians), fit error and the pulled-back distance of one bundled target."""
    case = load_case(ROOT / "examples" / case_name)
    options = case_options(case)
    target = read_trimesh(ROOT / "examples" / "targets" / name)
    same, fit, total = [], [], []
    for _ in range(repeats):
        tic = time.perf_counter()
        baseline = transfer(case_inputs(case), options)
        same.append(time.perf_counter() - tic)
        tic = time.perf_counter()
        inputs, target_fit = fit_target(case_inputs(case, target), options)
        fit.append(time.perf_counter() - tic)
        result = transfer(inputs, options)
        V, F, _ = output_mesh(result.vertices, inputs, target_fit)
        total.append(time.perf_counter() - tic)
    back = pulled_back(V, F, np.asarray(target.vertices, np.float64), case.meshes["target_rest"])
    d = np.linalg.norm(back - baseline.vertices, axis=1) * MM
    # the same with the mean offset along the ground removed: what is left is the result's own shape and pose
    up = np.eye(3)["xyz".index(options.up[-1])]
    offset = (back - baseline.vertices).mean(axis=0)
    along_ground = offset - up * (offset @ up)
    placed = np.linalg.norm(back - baseline.vertices - along_ground, axis=1) * MM
    quality = measure(result.vertices, metric_setup(inputs, options))
    return {"target": name, "case": case_name, "target_vertices": len(V), "same_s": statistics.median(same),
            "fit_s": statistics.median(fit), "total_s": statistics.median(total), "fit": target_fit.report(),
            "pulled_back_mean_mm": float(d.mean()), "pulled_back_max_mm": float(d.max()),
            "placed_mean_mm": float(placed.mean()), "ground_offset_mm": float(np.linalg.norm(along_ground) * MM),
            "inside": quality["penetration"]["non_adjacent"]["vertices"],
            "pairs_kept": quality["contacts"]["pairs_kept_fraction"], "mesh": (V, F, target.visual),
            "baseline": baseline.vertices, "template_faces": case.faces}


def refusal(name: str, case_name: str) -> dict:
    """The fit of a target it must refuse: its time and the FitError's reason and figures."""
    case = load_case(ROOT / "examples" / case_name)
    target = read_trimesh(ROOT / "examples" / "targets" / name)
    tic = time.perf_counter()
    try:
        fit_target(case_inputs(case, target), case_options(case))
    except FitError as err:
        return {"target": name, "case": case_name, "fit_s": time.perf_counter() - tic, "reason": str(err),
                "fit": err.error}
    raise SystemExit(f"{name}: the fit was not refused")


def render(rows: list[dict], path: Path) -> None:
    """Each target's result on its own mesh (textures sampled at its vertices) beside the same-topology one."""
    from bench.render import render_views
    panels = []
    for row in rows:
        V, F, visual = row["mesh"]
        colours = None
        if visual is not None and visual.kind == "texture":
            colours = np.asarray(visual.to_color().vertex_colors, float)[:, :3] / 255.0
        panels += [{"vertices": row["baseline"], "faces": row["template_faces"],
                    "title": f"{row['case']}\n(template)"},
                   {"vertices": V, "faces": F, "vertex_colors": colours,
                    "title": f"{row['target']}\n({len(V)} vertices)"}]
    render_views(panels, path, title="targets of another topology: same-topology result | on the target's mesh")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--render", type=Path, help="write a picture of the results here (PNG)")
    args = parser.parse_args(argv)
    rows = [measure_target(name, case, args.repeats) for name, case in TARGETS.items()]
    print("| target (case) | vertices | fit mean / max mm | beyond 1 % | fit s | total s | same-topology s | "
          "total / same | pulled back mean / max mm | ground offset mm | placed mean mm | inside | pairs kept |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        f = r["fit"]
        print(f"| {r['target']} ({r['case']}) | {r['target_vertices']} | {f['mean'] * MM:.1f} / {f['max'] * MM:.1f} | "
              f"{f['fraction_beyond_threshold']:.1%} | {r['fit_s']:.1f} | {r['total_s']:.1f} | {r['same_s']:.1f} | "
              f"{r['total_s'] / r['same_s']:.2f} | {r['pulled_back_mean_mm']:.1f} / {r['pulled_back_max_mm']:.1f} | "
              f"{r['ground_offset_mm']:.1f} | {r['placed_mean_mm']:.1f} | "
              f"{r['inside']} | {'–' if r['pairs_kept'] is None else format(r['pairs_kept'], '.0%')} |")
    for name, case in REFUSED.items():
        r = refusal(name, case)
        print(f"\n{r['target']} ({r['case']}), fit {r['fit_s']:.1f} s, largest part turn "
              f"{r['fit']['largest_turn_deg']:.1f} deg ({r['fit']['turned_part']}): {r['reason']}")
    if args.render is not None:
        render(rows, args.render)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
