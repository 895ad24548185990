"""A pose sequence as every reader of one gives it: the frames on one template, their rate and faces."""
from dataclasses import dataclass

import numpy as np


@dataclass
class FrameSequence:
    frames: np.ndarray          # (F, n, 3) float64
    fps: float | None = None
    faces: np.ndarray | None = None
    read: dict | None = None    # a skinned source's: what was read of its file (solver.io.skinning), warnings too
