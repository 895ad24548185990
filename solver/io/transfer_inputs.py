"""A transfer's inputs as the solver takes them, checked: the source's rest and pose on one template, the target
(on that template or a mesh of its own), and the part segmentation."""
from dataclasses import dataclass

import numpy as np
import trimesh

from solver.io.validate import check_mesh, check_same_template
from solver.segmentation import Segmentation, load_segmentation

@dataclass
class TransferInputs:
    """Validated inputs: three (n, 3) meshes sharing faces (m, 3), and a segmentation.

    target: the target's own mesh as read (trimesh.Trimesh, its visual kept) when the result goes onto it: a
    target of another topology than the source's, whose target_rest is None until solver.registration.target.fit_target
    puts the template fitted to it there, or a target with a texture or colours to carry on; else None.
    """
    source_rest: np.ndarray
    source_pose: np.ndarray
    target_rest: np.ndarray | None
    faces: np.ndarray
    segmentation: Segmentation
    target: trimesh.Trimesh | None = None

    @property
    def other_topology(self) -> bool:
        """Whether the target has a mesh of its own (not the source's vertices and faces)."""
        return self.target is not None and not shares_template(self.target.vertices, self.target.faces,
                                                               self.source_rest, self.faces)


def shares_template(V: np.ndarray, F: np.ndarray, V_ref: np.ndarray, F_ref: np.ndarray) -> bool:
    """Whether (V, F) has the vertex count and the very faces of (V_ref, F_ref)."""
    return len(V) == len(V_ref) and F.shape == F_ref.shape and bool(np.all(F == F_ref))


def validate_inputs(meshes: dict[str, tuple[np.ndarray, np.ndarray]], segmentation,
                    segmentation_name: str = "segmentation.json",
                    target: trimesh.Trimesh | None = None) -> TransferInputs:
    """Check the three meshes ``{name: (V, F)}`` (keys: source rest, source pose, target rest, in that order) and parse the segmentation.

    source_rest and source_pose share one template; target_rest may have a mesh of its own (any vertex count
    and faces: solver.registration.target fits the template to it). ``target``: target_rest as read with its visual
    (read_trimesh), kept for the output when it has one.
    """
    for name, (V, F) in meshes.items():
        check_mesh(name, V, F)
    (sr_name, (V_sr, F)), (sp_name, (V_sp, F_sp)), (_, (V_tr, F_tr)) = meshes.items()
    check_same_template({sr_name: (V_sr, F), sp_name: (V_sp, F_sp)})
    seg = load_segmentation(segmentation, len(V_sr), F, source=segmentation_name)
    same = shares_template(V_tr, F_tr, V_sr, F)
    textured = target is not None and target.visual is not None and target.visual.defined
    if same and not textured:
        return TransferInputs(V_sr, V_sp, V_tr, F, seg)
    own = target if textured else trimesh.Trimesh(V_tr, F_tr, process=False)
    return TransferInputs(V_sr, V_sp, V_tr if same else None, F, seg, own)
