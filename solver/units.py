"""The up axis, heights along it, the character's height and the ground: the lengths every ratio option refers to.

The solver divides all lengths by the character's height (character_height) before solving and multiplies them
back after, so that a character in centimetres and the same one in metres give the same result.
"""
import numpy as np


def up_vector(axis: str) -> np.ndarray:
    """Unit vector of an axis name such as 'y' or '-z'."""
    v = np.zeros(3)
    v["xyz".index(axis[-1])] = -1.0 if axis.startswith("-") else 1.0
    return v


def heights(V: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(n,) coordinate of each vertex along the unit ``up`` vector."""
    return V @ up


def character_height(V: np.ndarray, up: np.ndarray) -> float:
    """Extent of V along ``up``: the length every ratio option refers to."""
    h = heights(V, up)
    return float(h.max() - h.min())


def ground_height(source_pose: np.ndarray, up: np.ndarray, ground) -> float | None:
    """Ground height along ``up`` in input units, or None for no ground."""
    if ground == "none":
        return None
    if ground == "auto":
        return float(heights(source_pose, up).min())
    return float(ground)
