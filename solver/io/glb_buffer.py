"""Writing a GLB's binary chunk: arrays appended 4-byte aligned, each with its buffer view and accessor."""
import numpy as np

# Components per element of each glTF accessor type.
ACCESSOR_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


class GlbBuffer:
    """The one buffer of a GLB being built: ``blob`` (its bytes), ``views`` and ``accessors`` (pygltflib
    BufferView / Accessor, in the order added, so an accessor's index is its position)."""

    def __init__(self):
        self.blob = bytearray()
        self.views: list = []
        self.accessors: list = []

    @classmethod
    def extending(cls, gltf) -> "GlbBuffer":
        """The buffer of a loaded one-buffer GLB (pygltflib GLTF2 ``gltf``), its views and accessors kept, to add
        more arrays to (attach puts them all back)."""
        if len(gltf.buffers) != 1:
            raise ValueError(f"a GLB with {len(gltf.buffers)} buffers (one expected)")
        buf = cls()
        buf.blob = bytearray(gltf.binary_blob() or b"")
        buf.views, buf.accessors = list(gltf.bufferViews), list(gltf.accessors)
        return buf

    def add(self, array: np.ndarray, acc_type: str, component: int, target: int | None = None,
            minmax: bool = False) -> int:
        """Index of a new accessor of ``array`` (any shape, its bytes as they are in C order) read as ``acc_type``
        elements of ``component`` type; ``target`` the view's ARRAY_BUFFER / ELEMENT_ARRAY_BUFFER (None for
        animation and skin data); ``minmax``: the accessor's per-component min and max (glTF requires them
        on POSITION and animation inputs)."""
        import pygltflib as g
        view = self.view(array, target)
        flat = np.asarray(array).reshape(-1, ACCESSOR_WIDTH[acc_type])
        acc = g.Accessor(bufferView=view, componentType=component, count=len(flat), type=acc_type)
        if minmax:
            acc.min, acc.max = [float(x) for x in flat.min(0)], [float(x) for x in flat.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def view(self, array: np.ndarray, target: int | None = None) -> int:
        """Index of a new buffer view of ``array``'s bytes (C order), 4-byte aligned (a sparse accessor's
        indices and values are views with no accessor of their own)."""
        import pygltflib as g
        while len(self.blob) % 4:  # glTF: every view starts 4-byte aligned
            self.blob += b"\0"
        data = np.ascontiguousarray(array).tobytes()
        self.views.append(g.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=len(data), target=target))
        self.blob += data
        return len(self.views) - 1

    def attach(self, gltf) -> None:
        """Give the pygltflib GLTF2 ``gltf`` these accessors, views, its one buffer and the binary chunk."""
        import pygltflib as g
        gltf.accessors, gltf.bufferViews = self.accessors, self.views
        gltf.buffers = [g.Buffer(byteLength=len(self.blob))]
        gltf.set_binary_blob(bytes(self.blob))
