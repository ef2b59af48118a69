"""Reference model (7)-(12) and the feedforward ``u^r`` of Section 3, (23)-(26), with the right-hand side of (23)
derived again from (8), (10), (12) rather than copied from the transcribed (25), which has a sign error in
``beta_ref1`` and the wrong parameter in ``beta_ref2``: ``A_ref(theta) u^r = p_d'' - [viscous terms at the desired
velocities] - [Coulomb terms of the robot]`` (derivation: docs/theory/model.md, "Correction 3").
"""

from __future__ import annotations

import numpy as np

from .model import input_matrix, velocity_accelerations
from .params import Coefficients

__all__ = ["reference_derivative", "feedforward_rhs", "feedforward", "feedforward_batch"]


def reference_derivative(qr: np.ndarray, q: np.ndarray, ur: np.ndarray, co: Coefficients) -> np.ndarray:
    """Right-hand side of the reference model (7)-(12), scheduled on the robot state ``q``."""
    qr = np.asarray(qr, dtype=float)
    acc = velocity_accelerations(q, qr[[1, 3, 5]], ur, co)
    return np.array([qr[1], acc[0], qr[3], acc[1], qr[5], acc[2]])


def feedforward_rhs(q: np.ndarray, dp: np.ndarray, ddp: np.ndarray, co: Coefficients) -> np.ndarray:
    """``beta_ref`` of (25), derived from the model: what ``A_ref u^r`` must equal.

    ``dp = (x_d', y_d', theta_d')`` and ``ddp`` its derivative. The reference model's
    accelerations at the desired velocities with zero input are subtracted from
    the desired accelerations.
    """
    return np.asarray(ddp, dtype=float) - velocity_accelerations(q, dp, np.zeros(4), co)


def feedforward(q: np.ndarray, dp: np.ndarray, ddp: np.ndarray, co: Coefficients) -> np.ndarray:
    """Reference inputs ``u^r = A_ref^+ beta_ref`` of (26): the least-norm voltages.

    ``A_ref`` (24) is the input matrix of the accelerations at the robot's heading;
    it has full row rank 3 at every heading, so ``A_ref u^r = beta_ref`` holds exactly.
    """
    A_ref = input_matrix(q[4], co)
    return np.linalg.pinv(A_ref) @ feedforward_rhs(q, dp, ddp, co)


def feedforward_batch(q: np.ndarray, dp: np.ndarray, ddp: np.ndarray, co: Coefficients) -> np.ndarray:
    """:func:`feedforward` for stacks: ``q (N, 6)``, ``dp, ddp (N, 3)`` give ``u^r (N, 4)``."""
    q, dp, ddp = (np.asarray(a, dtype=float) for a in (q, dp, ddp))
    beta = ddp.T - velocity_accelerations(q.T, dp.T, np.zeros((4, q.shape[0])), co)
    # input_matrix broadcasts over an array of headings; its annotation (robot/model.py) says float
    A_ref = np.moveaxis(input_matrix(q[:, 4], co), -1, 0)  # type: ignore[arg-type]  # (N, 3, 4)
    return np.einsum("nij,jn->ni", np.linalg.pinv(A_ref), beta)
