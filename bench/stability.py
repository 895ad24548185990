"""How much a contact case's result moves when its target moves by almost nothing.

    python -m bench.stability [--root examples] [--noise-mm 0.5] [--seed 0] [--case NAME ...] [--set OPTION=JSON ...]

For each case with intended contacts: the transfer onto target_rest, and onto target_rest with every vertex
moved by ``--noise-mm`` in a seeded random direction (the size of a fit's or a scan's error). A pose the
contacts do not determine should be held by the least-change prior (solver.solve.pose.prior_metric), so the two
results should differ by about the noise; where they differ by much more, the solve follows the noise along a
direction nothing holds. Printed per case: mean and max displacement between the two results (mm); the
length of their mean difference (the whole body shifted, mm); the uniform scale that best takes the clean
result onto the noisy one (%: per-vertex noise lengthens every edge, by 0.35-0.6 % at 0.5 mm on the bundled
meshes, and the shape term, which holds edge lengths, grows the body by about as much: a true answer to the
noisy target, not a free direction); the mean displacement with that scale and shift removed (the pose's
share), the part that moved most then (its mean, mm), and the largest off-chain part turn against the naive
transfer in both (solver.evaluation.metrics.naturalness, degrees: the prior's own figure).
"""
import argparse
import json
from pathlib import Path

import numpy as np

from solver.evaluation.metrics import evaluate_case, metric_setup
from solver.solve.transfer import transfer
from solver.io.cases import case_inputs, case_options, list_cases, load_case

ROOT = Path(__file__).resolve().parents[1]
MM = 1000.0


def noisy(V: np.ndarray, size: float, seed: int) -> np.ndarray:
    """(n, 3) V (n, 3) with every vertex moved by ``size`` (V's units) in a random direction from ``seed``."""
    d = np.random.default_rng(seed).normal(size=V.shape)
    return V + size * d / np.linalg.norm(d, axis=1, keepdims=True)


def part_displacements(a: np.ndarray, b: np.ndarray, labels: np.ndarray, n_parts: int) -> np.ndarray:
    """(k,) mean distance between a and b (both (n, 3)) over each part's vertices."""
    d = np.linalg.norm(a - b, axis=1)
    return np.bincount(labels, d, n_parts) / np.maximum(np.bincount(labels, minlength=n_parts), 1)


def similarity(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    """Uniform scale s and shift t (3,) that best take a onto b (both (n, 3)), least squares: b ≈ s a + t."""
    ca, cb = a - a.mean(axis=0), b - b.mean(axis=0)
    s = float(np.sum(ca * cb) / np.sum(ca * ca))
    return s, b.mean(axis=0) - s * a.mean(axis=0)


def measure_case(path: Path, noise: float, seed: int, overrides: dict) -> dict:
    """The displacement between the transfer on target_rest and on its noisy copy, and both off-chain turns;
    ``overrides``: options over the case's default preset."""
    case = load_case(path)
    options = case_options(case, **overrides)
    clean = case_inputs(case)
    moved = case_inputs(case)
    moved.target_rest = noisy(clean.target_rest, noise, seed)
    a, b = transfer(clean, options).vertices, transfer(moved, options).vertices
    setup = metric_setup(clean, options)
    d = np.linalg.norm(a - b, axis=1) * MM
    scale, shift = similarity(a, b)
    posed = np.linalg.norm(scale * a + shift - b, axis=1)
    parts = part_displacements(scale * a + shift, b, clean.segmentation.labels, len(setup.parts)) * MM
    worst = int(np.argmax(parts))
    turns = [evaluate_case(case, V, options, setup)["naturalness"]["off_chain_max_deg"] for V in (a, b)]
    return {"case": case.name, "mean_mm": float(d.mean()), "max_mm": float(d.max()),
            "shift_mm": float(np.linalg.norm(b.mean(axis=0) - a.mean(axis=0)) * MM),
            "scale_pct": float((scale - 1.0) * 100), "posed_mean_mm": float(posed.mean() * MM),
            "worst_part": setup.parts[worst], "worst_part_mm": float(parts[worst]),
            "off_chain_deg": turns}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=ROOT / "examples")
    ap.add_argument("--noise-mm", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--case", nargs="*", help="only these case names")
    ap.add_argument("--set", nargs="*", default=[], metavar="OPTION=JSON", help="options over the default preset")
    args = ap.parse_args(argv)
    overrides = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    paths = [p for p in list_cases(args.root) if load_case(p).info.get("intended_contacts")
             and (not args.case or p.name in args.case)]
    print(f"| case | mean mm | max mm | mean shift mm | scale % | mean mm, scale and shift removed "
          f"| worst part then (mean mm) | off-chain max deg clean / noisy |")
    print("|---|---|---|---|---|---|---|---|")
    for path in paths:
        r = measure_case(path, args.noise_mm / MM, args.seed, overrides)
        print(f"| {r['case']} | {r['mean_mm']:.1f} | {r['max_mm']:.1f} | {r['shift_mm']:.1f} "
              f"| {r['scale_pct']:+.2f} | {r['posed_mean_mm']:.1f} | {r['worst_part']} ({r['worst_part_mm']:.1f}) "
              f"| {r['off_chain_deg'][0]:.1f} / {r['off_chain_deg'][1]:.1f} |", flush=True)


if __name__ == "__main__":
    main()
