"""LQR / LQI gains from the continuous algebraic Riccati equation (paper section 4.3.1).

The cost is ``J = int_0^inf (x'Q x + u'R u) dt`` (the paper prints the limits -inf..0; NOTES.md
item 10), minimised by ``u = -K x`` with ``K = R^-1 B' P`` where ``P`` solves
``A'P + PA - P B R^-1 B' P + Q = 0``. ``P`` is the cost-to-go matrix (``x'Px`` is the optimal
cost from ``x``, and a Lyapunov function of the closed loop), not a covariance. The Riccati
equation is solved by :func:`scipy.linalg.solve_continuous_are`; nothing here is hand-written.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from offboard.errors import InputError

# The linearised channel of section 4.3.1 with an integral state: x = (xi, e, e'), xi' = e,
# e'' = v. A feedback-linearized output (z, phi, theta, psi) and the outer x, y loop all have
# this form.
LQI_A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
LQI_B = np.array([[0.0], [0.0], [1.0]])


def lqr(a: ArrayLike, b: ArrayLike, q: ArrayLike, r: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(K, P)`` of the infinite-horizon continuous LQR for ``x' = A x + B u``."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    q = np.atleast_2d(np.asarray(q, dtype=float))
    r = np.atleast_2d(np.asarray(r, dtype=float))
    n, m = b.shape
    if a.shape != (n, n) or q.shape != (n, n) or r.shape != (m, m):
        raise InputError(f"LQR: shapes do not agree (A {a.shape}, B {b.shape}, Q {q.shape}, R {r.shape})")
    if np.any(np.linalg.eigvalsh(0.5 * (q + q.T)) < -1e-12):
        raise InputError("LQR: Q must be positive semi-definite")
    if np.any(np.linalg.eigvalsh(0.5 * (r + r.T)) <= 0.0):
        raise InputError("LQR: R must be positive definite")
    try:
        import scipy.linalg  # here: a command that builds no LQR law does not load scipy

        p = scipy.linalg.solve_continuous_are(a, b, q, r)
    except (np.linalg.LinAlgError, ValueError) as error:
        raise InputError(f"LQR: the Riccati equation has no stabilising solution ({error})") from None
    k = np.linalg.solve(r, b.T @ p)
    return k, p


def lqi_channel(q_integral: float, q_error: float, q_rate: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Gains ``K = (k_i, k_p, k_d)`` and ``P`` (3 x 3) of one LQI double-integrator channel
    with ``Q = diag(q_integral, q_error, q_rate)`` and ``R = r``."""
    k, p = lqr(LQI_A, LQI_B, np.diag([q_integral, q_error, q_rate]), [[r]])
    return k[0], p


def closed_loop_poles(k: ArrayLike) -> np.ndarray:
    """Eigenvalues of ``A - B K`` of an LQI channel (for checks and reports)."""
    return np.linalg.eigvals(LQI_A - LQI_B @ np.atleast_2d(k))
