"""Quick software previews of meshes with matplotlib (no OpenGL needed).

``render_views`` draws each panel's mesh side by side, front view on the top row and,
optionally, a side view underneath, with Lambert shading by face normal and a
painter's-algorithm depth sort. It is meant for eyeballing example cases and solver
results, not for pretty pictures.

The projection is orthographic and done here in numpy, then drawn as one 2-D
``PolyCollection`` per view: that is the same picture a ``Poly3DCollection`` would give
with an orthographic camera, but several times faster for 27k-face meshes because
matplotlib's 3-D machinery re-projects and re-sorts every face on each draw.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # headless: previews are written by tools and benchmarks

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

# View name -> (screen-right axis, screen-up axis, towards-camera axis), all unit
# vectors in the mesh's frame (Y up, the character facing +Z).
VIEWS = {
    "front": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    # Seen from the character's left (+X): its front (+Z) points to the screen's left.
    "side": (np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])),
}
BASE_COLOR = np.array([0.78, 0.72, 0.64])
# Light direction in camera space (right, up, towards camera): from the upper left,
# mostly frontal, so every visible face gets some light.
LIGHT = np.array([-0.35, 0.45, 0.82])
AMBIENT = 0.28


def _project(vertices: np.ndarray, view: str) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic projection of (n, 3) vertices: (n, 2) screen xy and (n,) depth
    (larger = nearer the camera), in the mesh's units."""
    right, up, back = VIEWS[view]
    return np.stack([vertices @ right, vertices @ up], axis=1), vertices @ back


def _face_shading(vertices: np.ndarray, faces: np.ndarray, view: str) -> np.ndarray:
    """(m,) Lambert intensity in [AMBIENT, 1] per face for ``view``'s camera light.

    Normals are taken two-sided (abs) so inverted or open parts still read as lit."""
    right, up, back = VIEWS[view]
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    light_world = LIGHT[0] * right + LIGHT[1] * up + LIGHT[2] * back
    light_world /= np.linalg.norm(light_world)
    return AMBIENT + (1.0 - AMBIENT) * np.abs(normals @ light_world)


def _draw_mesh(ax, vertices: np.ndarray, faces: np.ndarray, view: str,
               vertex_colors: np.ndarray | None, limits) -> None:
    """Draw one mesh on a 2-D axis ``ax``, faces sorted back to front."""
    xy, depth = _project(vertices, view)
    order = np.argsort(depth[faces].mean(axis=1))  # painter's algorithm: far first
    faces = faces[order]
    shade = _face_shading(vertices, faces, view)
    if vertex_colors is None:
        base = np.broadcast_to(BASE_COLOR, (len(faces), 3))
    else:
        base = np.asarray(vertex_colors, dtype=float)[faces].mean(axis=1)
    colors = np.clip(base * shade[:, None], 0.0, 1.0)
    collection = PolyCollection(xy[faces], facecolors=colors, edgecolors=colors,
                                linewidths=0.15, antialiaseds=False)
    ax.add_collection(collection)
    (x0, x1), (y0, y1) = limits
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.axis("off")


def _view_limits(panels: list[dict], view: str, margin: float = 0.04):
    """Shared screen-space limits ((x0, x1), (y0, y1)) so all panels of a row use one
    scale; each panel is centred on its own mesh horizontally."""
    spans, y_lo, y_hi = [], np.inf, -np.inf
    for panel in panels:
        xy, _ = _project(np.asarray(panel["vertices"], dtype=float), view)
        spans.append(np.ptp(xy[:, 0]))
        y_lo, y_hi = min(y_lo, xy[:, 1].min()), max(y_hi, xy[:, 1].max())
    half_width = max(spans) / 2 + margin
    return half_width, (y_lo - margin, y_hi + margin)


def render_views(panels: list[dict], path, title: str | None = None,
                 side_view: bool = True, dpi: int = 80, panel_size: float = 2.6) -> None:
    """Render ``panels`` side by side to the PNG ``path``.

    Args:
        panels: list of dicts with "vertices" (n, 3) (Y up, character facing +Z),
            "faces" (m, 3) int, "title" str, and optional "vertex_colors" (n, 3) in 0..1.
        path: output PNG file.
        title: optional figure title.
        side_view: add a second row seen from the character's left (+X).
        dpi, panel_size: output resolution and size of one panel in inches.
    """
    views = ["front", "side"] if side_view else ["front"]
    fig, axes = plt.subplots(len(views), len(panels), squeeze=False,
                             figsize=(panel_size * len(panels), panel_size * 1.45 * len(views)))
    for row, view in enumerate(views):
        half_width, y_limits = _view_limits(panels, view)
        for col, panel in enumerate(panels):
            vertices = np.asarray(panel["vertices"], dtype=float)
            faces = np.asarray(panel["faces"], dtype=np.int64)
            cx = np.median(_project(vertices, view)[0][:, 0])
            limits = ((cx - half_width, cx + half_width), y_limits)
            ax = axes[row, col]
            _draw_mesh(ax, vertices, faces, view, panel.get("vertex_colors"), limits)
            if row == 0:
                ax.set_title(panel.get("title", ""), fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
