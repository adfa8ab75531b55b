"""Cosine-series terrain elevation model of paper section 2.2.

Math names: p_hat = p_x / L (normalised downrange, eq 9), c = [c_0 .. c_n] coefficients.
Written once for numpy arrays and CasADi symbols: pass `cos` (np.cos or casadi.cos).
"""

from __future__ import annotations

import math

import numpy as np


def cosine_series(p_hat, c, cos=np.cos):
    """h_t(p_hat) = sum_k c_k cos(k pi p_hat)."""
    # eq (10)
    total = c[0] * cos(0 * p_hat)
    for k in range(1, len(c) if not hasattr(c, "numel") else c.numel()):
        total = total + c[k] * cos(k * math.pi * p_hat)
    return total
