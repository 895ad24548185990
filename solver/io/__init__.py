"""Reading and writing meshes, pose sequences and bundled cases, and the checks on them."""
