"""Checks on the three input meshes before anything is solved.

Every failure is an InputError naming the file and what is wrong with it.
"""
import numpy as np

from solver.errors import InputError

DEGENERATE_AREA = 1e-12   # relative to the squared bounding-box diagonal
DEGENERATE_FRACTION = 0.01
# a vertex this many times farther from the mesh's median point than the median vertex is a stray one (a
# coordinate of 1e30 otherwise shows as every face degenerate, the bounding box being all of it)
STRAY_FACTOR = 1e4


def check_mesh(name: str, V: np.ndarray, F: np.ndarray) -> None:
    """One mesh on its own: finite coordinates, faces in range, few degenerate faces."""
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise InputError(name, f"vertices must be an (n, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(name, f"faces must be triangles, got shape {F.shape}")
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise InputError(name, f"vertex {int(np.argmax(bad))} has a non-finite coordinate "
                               f"({int(bad.sum())} such vertices)")
    if F.min() < 0 or F.max() >= len(V):
        raise InputError(name, f"face index {int(F.max() if F.max() >= len(V) else F.min())} is out of "
                               f"range for {len(V)} vertices")
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if repeated.any():  # the part tree's nested dissection (METIS) crashed or spun on one such face
        f = int(np.argmax(repeated))
        a, b, c = (int(x) for x in F[f])
        twice = a if a in (b, c) else b
        raise InputError(name, f"face {f} repeats vertex {twice} ({a} {b} {c}; {int(repeated.sum())} such "
                               "faces): remove the degenerate faces")
    distance = np.linalg.norm(V - np.median(V, axis=0), axis=1)
    typical = float(np.median(distance))
    if typical > 0 and distance.max() > STRAY_FACTOR * typical:
        v = int(np.argmax(distance))
        raise InputError(name, f"vertex {v} lies at ({', '.join(f'{x:.6g}' for x in V[v])}), {distance[v]:.3g} from "
                               f"the mesh's middle, {distance[v] / typical:.3g} times as far as its median vertex: "
                               "a stray vertex")
    T = V[F]
    area2 = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    diag2 = float(np.sum((V.max(0) - V.min(0)) ** 2)) or 1.0
    degenerate = repeated | (area2 <= DEGENERATE_AREA * diag2)
    if degenerate.mean() > DEGENERATE_FRACTION:
        raise InputError(name, f"{int(degenerate.sum())} of {len(F)} faces are degenerate "
                               f"(more than {DEGENERATE_FRACTION:.0%})")


def check_same_template(meshes: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    """All meshes share the first one's vertex count and faces (point-to-point correspondence)."""
    (ref_name, (V0, F0)), *rest = meshes.items()
    for name, (V, F) in rest:
        if len(V) != len(V0):
            raise InputError(name, f"{len(V)} vertices, {ref_name} has {len(V0)}")
        if F.shape != F0.shape:
            raise InputError(name, f"{len(F)} faces, {ref_name} has {len(F0)}")
        differ = np.any(F != F0, axis=1)
        if differ.any():
            raise InputError(name, f"face {int(np.argmax(differ))} differs from {ref_name} "
                                   f"({int(differ.sum())} faces differ): meshes must share one template")
