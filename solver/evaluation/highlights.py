"""Per-vertex flags of a result for display: which vertices penetrate, which contacts are kept or lost.

The quality report (solver.evaluation.metrics) says how many; a viewer needs which. Each
list is computed with the very measures of solver.evaluation.metrics (same counted
pairs, same inside test, same 2t kept rule), so the colours on screen agree
with the numbers in the report.
"""
import numpy as np

from solver.units import heights
from solver.terms.inside import DEPTH_TOLERANCE
from solver.evaluation.metrics import MetricSetup, counted_penetrations, kept_contacts


def _ids(*arrays: np.ndarray) -> list[int]:
    """Sorted distinct vertex indices of the arrays, as plain ints (JSON-ready)."""
    joined = np.concatenate([np.asarray(a, dtype=np.int64).ravel() for a in arrays]) if arrays else np.zeros(0)
    return [int(i) for i in np.unique(joined)]


def highlights(V: np.ndarray, setup: MetricSetup) -> dict:
    """Vertex index lists of result ``V`` (n, 3), JSON-ready.

    penetrating: inside a part they must not enter (solver.evaluation.metrics' counted pairs);
    below_ground: under the ground by more than rounding;
    contacts_kept: vertices of source_pose's contacts (pairs and ground) still
    within 2t in V; contacts_lost: the other contact vertices (a vertex in a
    kept and a lost pair counts as kept).
    """
    V = np.asarray(V, dtype=np.float64)
    pens, _ = counted_penetrations(V, setup)
    below = np.zeros(0, np.int64)
    if setup.ground is not None:
        below = np.flatnonzero(setup.ground - heights(V, setup.up) > DEPTH_TOLERANCE * setup.height)
    pairs_kept, ground_kept = kept_contacts(V, setup)
    i = setup.contacts.pairs[:, 0] if len(setup.contacts.pairs) else np.zeros(0, np.int64)
    ground = setup.contacts.ground
    kept = _ids(i[pairs_kept], ground[ground_kept])
    lost = sorted(set(_ids(i[~pairs_kept], ground[~ground_kept])) - set(kept))
    return {"vertex_count": int(len(V)), "penetrating": _ids(pens.vertex), "below_ground": _ids(below),
            "contacts_kept": kept, "contacts_lost": lost}
