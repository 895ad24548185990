"""Row-wise arithmetic on (m, 3) arrays that numpy's reductions do slowly."""
import numpy as np


def squared_norms(X: np.ndarray) -> np.ndarray:
    """(m,) x² + y² + z² of every row of X (m, 3).

    Bit for bit np.sum(X ** 2, axis=1) (the same three terms added in the same order), in about a fifth of
    its time: numpy reduces a 3-wide axis row by row, here each column is one vector operation.
    """
    return X[:, 0] * X[:, 0] + X[:, 1] * X[:, 1] + X[:, 2] * X[:, 2]
