"""Checks on the three input meshes before anything is solved.

Every failure is an InputError naming the file and what is wrong with it: the vertex, the face and the
coordinate, so that the one line the command line prints (or the API's reason) says where to look.
"""
import numpy as np

from solver.errors import InputError

DEGENERATE_AREA = 1e-12   # relative to the squared bounding-box diagonal
DEGENERATE_FRACTION = 0.01
# a face whose doubled area is under this fraction of its longest edge squared is flat to float precision: its
# cotangent weights are infinite, or NaN where two corners coincide, and the NaN left self-loops in the graph of
# the part tree's nested dissection, which made METIS abort (``free(): invalid size``) as a repeated index did;
# the thinnest face of the bundled meshes is 1e-3
FLAT = 1e-12
# the largest coordinate and the smallest extent taken, far inside what the solver's arithmetic survives: the
# bundled bodies scaled by 1e50 and by 1e-50 solved, by 1e100 and 1e-100 stopped in SuperLU ("Factor is exactly
# singular"), by 1e-200 aborted in METIS (``munmap_chunk(): invalid pointer``: squared lengths underflow)
MAX_COORDINATE = 1e30
MIN_EXTENT = 1e-30
# a vertex this many times farther from the mesh's median point than the median vertex is a stray one (a
# coordinate of 1e30 otherwise shows as every face degenerate, the bounding box being all of it)
STRAY_FACTOR = 1e4


def check_mesh(name: str, V: np.ndarray, F: np.ndarray) -> None:
    """One mesh on its own: finite coordinates of a size the solver takes, faces in range with three distinct
    corners that are not on one line, no stray vertex, few degenerate faces."""
    _check_arrays(name, V, F)
    _check_finite(name, V)
    _check_indices(name, V, F)
    _check_repeated(name, F)
    _check_stray(name, V)
    _check_magnitude(name, V)
    _check_extent(name, V)
    area2, lengths2 = _doubled_areas(V, F)
    _check_flat(name, V, F, area2, lengths2)
    _check_degenerate(name, V, F, area2)


def _check_arrays(name: str, V: np.ndarray, F: np.ndarray) -> None:
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise InputError(name, f"vertices must be an (n, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise InputError(name, f"faces must be triangles, got shape {F.shape}")


def _check_finite(name: str, V: np.ndarray) -> None:
    bad = ~np.isfinite(V)
    if bad.any():
        v, axis = (int(x) for x in np.argwhere(bad)[0])
        count = int(bad.any(axis=1).sum())
        raise InputError(name, f"vertex {v} has a non-finite coordinate: {'xyz'[axis]} = {V[v, axis]} "
                               f"({count} such {'vertex' if count == 1 else 'vertices'})")


def _check_indices(name: str, V: np.ndarray, F: np.ndarray) -> None:
    outside = (F < 0) | (F >= len(V))
    if outside.any():
        f, corner = (int(x) for x in np.argwhere(outside)[0])
        raise InputError(name, f"face index {int(F[f, corner])} (face {f}) is out of range for {len(V)} vertices")


def _check_repeated(name: str, F: np.ndarray) -> None:
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if repeated.any():  # the part tree's nested dissection (METIS) crashed or spun on one such face
        f = int(np.argmax(repeated))
        a, b, c = (int(x) for x in F[f])
        twice = a if a in (b, c) else b
        raise InputError(name, f"face {f} repeats vertex {twice} ({a} {b} {c}; {int(repeated.sum())} such "
                               "faces): remove the degenerate faces")


def _check_magnitude(name: str, V: np.ndarray) -> None:
    v, axis = (int(x) for x in np.unravel_index(np.argmax(np.abs(V)), V.shape))
    if abs(V[v, axis]) > MAX_COORDINATE:
        raise InputError(name, f"vertex {v} has coordinate {'xyz'[axis]} = {V[v, axis]:.3g}, beyond "
                               f"±{MAX_COORDINATE:g}: scale the mesh down (it is solved at unit height, whatever its "
                               "units)")


def _check_extent(name: str, V: np.ndarray) -> None:
    extent = V.max(axis=0) - V.min(axis=0)
    axis = int(np.argmax(extent))
    if extent[axis] < MIN_EXTENT:
        raise InputError(name, f"its vertices span {extent[axis]:.3g} along {'xyz'[axis]}, their widest, under "
                               f"{MIN_EXTENT:g}: scale the mesh up (it is solved at unit height, whatever its units)")


def _point(p: np.ndarray) -> str:
    return f"({', '.join(f'{x:.6g}' for x in p)})"


def _check_stray(name: str, V: np.ndarray) -> None:
    D = V - np.median(V, axis=0)
    distance = np.hypot(np.hypot(D[:, 0], D[:, 1]), D[:, 2])  # no square of a coordinate of 1e300 (inf)
    typical = float(np.median(distance))
    if typical > 0 and distance.max() > STRAY_FACTOR * typical:
        v = int(np.argmax(distance))
        raise InputError(name, f"vertex {v} lies at {_point(V[v])}, {distance[v]:.3g} from the mesh's middle, "
                               f"{distance[v] / typical:.3g} times as far as its median vertex: a stray vertex")


def _doubled_areas(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m,) doubled area of each face and (m, 3) squared length of each of its edges (b-a, c-b, a-c)."""
    T = V[F]
    edges = np.stack([T[:, 1] - T[:, 0], T[:, 2] - T[:, 1], T[:, 0] - T[:, 2]], axis=1)
    return np.linalg.norm(np.cross(edges[:, 0], edges[:, 1]), axis=1), np.einsum("fek,fek->fe", edges, edges)


def _check_flat(name: str, V: np.ndarray, F: np.ndarray, area2: np.ndarray, lengths2: np.ndarray) -> None:
    flat = area2 <= FLAT * lengths2.max(axis=1)
    if not flat.any():
        return
    f = int(np.argmax(flat))
    corners = [int(x) for x in F[f]]
    short = int(np.argmin(lengths2[f]))
    if lengths2[f, short] == 0:
        a, b = corners[short], corners[(short + 1) % 3]
        how = f"its corners {a} and {b} coincide at {_point(V[a])}"
    else:
        how = "its corners lie on one line, " + ", ".join(f"{v} at {_point(V[v])}" for v in corners)
    raise InputError(name, f"face {f} ({' '.join(map(str, corners))}) has zero area: {how} "
                           f"({int(flat.sum())} such faces): remove the degenerate faces")


def _check_degenerate(name: str, V: np.ndarray, F: np.ndarray, area2: np.ndarray) -> None:
    diag2 = float(np.sum((V.max(0) - V.min(0)) ** 2))
    degenerate = area2 <= DEGENERATE_AREA * diag2
    if degenerate.mean() > DEGENERATE_FRACTION:
        f = int(np.argmax(degenerate))
        raise InputError(name, f"{int(degenerate.sum())} of {len(F)} faces are degenerate (more than "
                               f"{DEGENERATE_FRACTION:.0%}, face {f} ({' '.join(str(int(x)) for x in F[f])}) the "
                               f"first): their areas are under {DEGENERATE_AREA:g} of the bounding box's diagonal "
                               "squared")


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
