"""Cosine-series terrain elevation model of paper section 2.2.

Math names: p_hat = p_x / L (normalised downrange, eq 9), c = [c_0 .. c_n] coefficients.
Written once for numpy arrays and CasADi symbols: pass `cos` (np.cos or casadi.cos).
"""

from __future__ import annotations

import math

import numpy as np


def cosine_series(p_hat, c, cos=np.cos):
    """h_t(p_hat) = sum_k c_k cos(k pi p_hat), evaluated with one cosine.

    cos(k theta) = T_k(cos theta) (Chebyshev polynomials), so h_t = sum_k c_k T_k(x) with
    x = cos(pi p_hat), summed by Clenshaw's recurrence b_k = c_k + 2 x b_{k+1} - b_{k+2},
    h_t = c_0 + x b_1 - b_2, which is backward stable for |x| <= 1. In a CasADi graph this is one cos
    and about 3n multiply-adds per evaluation (derivatives: one sin) instead of n + 1 cosines: the
    NLP functions and their derivatives are several times cheaper and compile much faster.
    Agrees with the direct sum to round-off (a few ulp of sum |c_k|; test_terrain.py).
    """
    # eq (10)
    n = len(c) if not hasattr(c, "numel") else c.numel()
    x = cos(math.pi * p_hat)
    b1 = 0 * x
    b2 = 0 * x
    for k in range(n - 1, 0, -1):
        b1, b2 = c[k] + 2 * x * b1 - b2, b1
    return c[0] + x * b1 - b2
