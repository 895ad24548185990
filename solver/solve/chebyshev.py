"""Chebyshev semi-iterative acceleration of the transfer's iteration (Wang 2015, "A Chebyshev
semi-iterative approach for accelerating projective and position-based dynamics").

ARAP's local-global steps converge slowly on what a transfer changes most, the body's large, smooth
changes of height and girth: the edge error still falls ~1 % an iteration after 15 of them, with the
pose steps frozen as much as without. Each iterate is instead taken beyond the step, from the iterate
two before: x_{k+1} = ω_{k+1} (Φ(x_k) − x_{k−1}) + x_{k−1}, Φ one whole iteration (shape, volume and
pose steps), with the weights of the Chebyshev polynomials of an estimate ρ of the iteration's spectral
radius. An iteration that raised the total energy restarts the weights from a plain step (Wang's
safeguard). At ρ = 0.9 the extrapolation no longer settles (a contact-free pose that stopped at 15
iterations runs to the cap, a free forearm turns 2°), so ρ is kept below that.
"""
from dataclasses import dataclass

import numpy as np


@dataclass
class Chebyshev:
    """The extrapolation's state: rho the estimated spectral radius (0 < ρ < 1), start the first iteration
    extrapolated (the first steps move the whole body and change which pairs are near), omega the weight
    of the last iteration (1: a plain one; None: restarted, the next one is plain)."""
    rho: float
    start: int
    omega: float | None = 1.0

    def extrapolate(self, iteration: int, V: np.ndarray, older: np.ndarray | None) -> np.ndarray:
        """(n, 3) the iterate after ``iteration``: V = Φ(x_k) (n, 3) taken on from ``older`` = x_{k−1}."""
        if self.omega is None:  # restarted: this step is plain, the weights start again after it
            self.omega = 1.0
            return V
        if iteration < self.start or older is None:
            return V
        r2 = self.rho * self.rho
        self.omega = 2 / (2 - r2) if self.omega == 1.0 else 4 / (4 - r2 * self.omega)
        return self.omega * (V - older) + older

    def restart(self) -> None:
        """A new weight sequence from a plain step: the last iteration raised the energy."""
        self.omega = None
