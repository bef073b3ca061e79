"""SOAP's reward update (eq. 5), shared by the online teaching loop and the batch learner."""

from __future__ import annotations

import numpy as np


def soap_update(
    w: np.ndarray, phi_prev: np.ndarray, phi_cur: np.ndarray, p: int, alpha: float
) -> np.ndarray:
    """w + alpha (Phi(zeta_j) - Phi(zeta_{j-1})) p_j, as a new array."""
    return w + alpha * (phi_cur - phi_prev) * p
