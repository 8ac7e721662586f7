"""Seeds of the search: the saturating PD tracker (mjvault.tracker) and the poly6 fit.

Open-loop torques drive a chaotic triple pendulum: from zero torques the pole force
folds the arms back over the head within 0.05 s. A feedback controller that tracks
joint-angle references survives that, and its applied torque history, fitted to the
poly6 form, is a starting point for the open-loop optimisation (DESIGN §7).
"""

from __future__ import annotations

import numpy as np

from mjvault.torques import Poly6Torques
from mjvault.tracker import Tracker

__all__ = ["Tracker", "fit_poly6"]


def fit_poly6(t, torques) -> Poly6Torques:
    """Least-squares poly6 fit (thesis eq. 1) to sampled torques of shape (3, n).

    Solved in normalised time for conditioning, then mapped back to coefficients of t.
    """
    t = np.asarray(t, dtype=float)
    scale = float(t[-1]) if t[-1] > 0 else 1.0
    s = t / scale
    coeffs = []
    for row in np.asarray(torques, dtype=float):
        c_s = np.polynomial.polynomial.polyfit(s, row, 6)  # low → high in s
        c_t = [c_s[k] / scale**k for k in range(7)]
        coeffs.append(tuple(float(c) for c in reversed(c_t)))
    return Poly6Torques(*coeffs)


