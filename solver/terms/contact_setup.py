"""The contacts of one source pose as a solve holds them: which (part, vertex) pairs count, every contact recorded,
their groups with what the options hold.

One definition for the solver (solver.solve.transfer), the contact listing before a solve and the quality
measures (solver.evaluation.metrics), so that a measure counts the contacts the solver held.
"""
from typing import NamedTuple

import numpy as np

from solver.options import TransferOptions
from solver.segmentation import PartGeometry, Segmentation
from solver.terms.contact import SourceContacts, checked_pairs, record_contacts
from solver.terms.contact_groups import ContactGroup, chosen_groups, held_contacts
from solver.units import up_vector


class ContactSetup(NamedTuple):
    """testable (k, n) bool: the (part, vertex) pairs that count in this pose (solver.terms.contact.checked_pairs);
    recorded: every contact of the pose; groups: their groups with what the options hold
    (solver.terms.contact_groups.chosen_groups). A tuple, so ``testable, recorded, groups = ...`` unpacks it."""
    testable: np.ndarray
    recorded: SourceContacts
    groups: list[ContactGroup]

    @property
    def held(self) -> SourceContacts:
        """The recorded contacts the held groups cover."""
        return held_contacts(self.recorded, self.groups)


def contact_setup(rest: np.ndarray, pose: np.ndarray, faces: np.ndarray, seg: Segmentation, geo: PartGeometry,
                  seam_free: np.ndarray, options: TransferOptions, ground: float | None,
                  retreat: np.ndarray | None = None, height: float = 1.0,
                  inside_test: str | None = None) -> ContactSetup:
    """The ContactSetup of ``pose`` (n, 3), a pose of the source whose rest shape is ``rest`` (n, 3), on a mesh of
    ``faces`` (m, 3) with parts ``seg`` and ``geo`` (of rest).

    seam_free (k, n): the pairs that may count in any pose (solver.terms.contact.seam_free_pairs); ground: its
    height or None; retreat (n,): the target's surface_retreat, which tells girth contacts (None: no target known).
    Lengths in the meshes' units, ``height`` the character's height in them (1: height units, the solver's), so
    the threshold t is options.contact_threshold_ratio × height. inside_test: 'winding' or 'ray' (None: the
    options'); the measures always take the winding number.
    """
    o = options
    t = o.contact_threshold_ratio * height
    testable = checked_pairs(seam_free, pose, seg, geo, inside_test or o.inside_test)
    recorded = record_contacts(pose, geo, testable, t, up_vector(o.up), ground, seg.labels, o.adjacent_contacts)
    return ContactSetup(testable, recorded, chosen_groups(recorded, rest, geo, seg, faces, t, o, retreat))
