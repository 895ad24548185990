"""A skinned character as read from a glTF file: its welded bind pose, skin weights and joint tree, what both the
animation (solver.io.skinning) and the segmentation from the weights (solver.io.skin_segmentation) take."""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from solver.io.gltf_scene import Character, GltfDocument
from solver.io.weld import Weld
from solver.mesh import vertex_adjacency


@dataclass
class SkinnedMesh:
    """The skinned character of a glTF file and what animating it needs, its seams welded (solver.io.weld)."""
    name: str                       # the file, for errors
    rest: np.ndarray                # (n, 3) bind pose in the scene's units (node transforms and scale applied)
    faces: np.ndarray               # (m, 3) int64, welded
    weights: sp.csr_matrix          # (n, J) skin weights, rows summing to 1
    joint_names: list[str]          # (J,) node names (``joint_<k>`` for unnamed nodes)
    joint_parents: np.ndarray       # (J,) index of the parent joint, -1 for the root
    inverse_bind: np.ndarray        # (J, 4, 4) inverse bind matrices
    joint_nodes: np.ndarray         # (J,) node index of each joint
    bind: np.ndarray                # (n, 3) the positions the skinning matrices G_j IBM_j apply to (POSITION)
    weld: Weld                      # the file's vertices (all primitives, in order) <-> the welded ones
    character: Character            # which meshes of the file these are
    doc: GltfDocument               # the document (nodes, animations, buffers)

    def summary(self) -> dict:
        """JSON-ready: what was read (meshes, vertices before and after welding, pieces, size, joints)."""
        count, _ = connected_components(vertex_adjacency(self.faces, len(self.rest)), directed=False)
        extent = np.ptp(self.rest, axis=0)
        return {"file": self.name, "character": self.character.label,
                "meshes": list(dict.fromkeys(p.label for p in self.character.primitives)),
                "ignored_meshes": self.character.ignored, "file_vertices": int(len(self.weld.of)),
                "vertices": int(len(self.rest)), "seam_copies_welded": int(self.weld.seams),
                "faces": int(len(self.faces)), "pieces": int(count), "joints": len(self.joint_names),
                "extent": [round(float(x), 6) for x in extent]}
