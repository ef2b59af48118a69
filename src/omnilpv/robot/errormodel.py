"""The exact quasi-LPV error model (13) and its switching polytopic bounds (Section 5).

Errors ``e = q_r - q``, new inputs ``du = u^r - u``. Because the reference model
(7)-(12) is scheduled on the robot's own heading, angular speed and velocity
signs, the Coulomb terms cancel and, with ``s = sin(theta)``, ``c = cos(theta)``,

.. code-block:: text

    e1' = e2
    e2' = th1 e2 + th2 e4 + bx(theta) . du,   bx = (-B21 s, B12 c, -B23 s, B14 c)
    e3' = e4
    e4' = th3 e2 + (A11 + A22 - th1) e4 + by(theta) . du,   by = (B21 c, B12 s, B23 c, B14 s)
    e5' = e6
    e6' = A33 e6 + (B31, B32, B33, B34) . du

with no linearisation (PAPER-NOTES §4). ``A`` depends on ``th1..th3``, ``B`` on
``th4 = sin(theta)``, ``th5 = cos(theta)`` only.
"""

from __future__ import annotations

import numpy as np

from ..lpv.polytope import Box
from ..lpv.regions import CirclePartition
from ..lpv.synthesis import PolytopicRegion, SwitchingPolytopicSystem
from .params import Coefficients

__all__ = [
    "scheduling_parameters",
    "state_matrix",
    "input_matrix_lpv",
    "error_matrices",
    "theta_box",
    "polytopic_system",
]


def scheduling_parameters(q: np.ndarray, co: Coefficients) -> np.ndarray:
    """The varying parameters ``theta(t)`` below (13), from the robot state ``q``.

    ``q`` may be one state ``(6,)`` or a stack ``(..., 6)``; the result has shape ``(..., 5)``.
    """
    q = np.asarray(q, dtype=float)
    theta, omega = q[..., 4], q[..., 5]
    s, c = np.sin(theta), np.cos(theta)
    cross = (co.A11 - co.A22) * s * c
    return np.stack([co.A11 * c**2 + co.A22 * s**2, cross - omega, cross + omega, s, c], axis=-1)


def state_matrix(th1: np.ndarray, th2: np.ndarray, th3: np.ndarray, co: Coefficients) -> np.ndarray:
    """``A(theta)`` of (13): affine in ``th1, th2, th3`` (scalars or arrays; shape ``(..., 6, 6)``)."""
    th1, th2, th3 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (th1, th2, th3)))
    A = np.zeros(th1.shape + (6, 6))
    A[..., 0, 1] = 1.0
    A[..., 1, 1], A[..., 1, 3] = th1, th2
    A[..., 2, 3] = 1.0
    A[..., 3, 1], A[..., 3, 3] = th3, co.A11 + co.A22 - th1
    A[..., 4, 5] = 1.0
    A[..., 5, 5] = co.A33
    return A


def input_matrix_lpv(th4: np.ndarray, th5: np.ndarray, co: Coefficients) -> np.ndarray:
    """``B(theta)`` of (13): linear in ``th4 = sin`` and ``th5 = cos`` (shape ``(..., 6, 4)``)."""
    s, c = np.broadcast_arrays(np.asarray(th4, dtype=float), np.asarray(th5, dtype=float))
    B = np.zeros(s.shape + (6, 4))
    B[..., 1, :] = np.stack([-co.B21 * s, co.B12 * c, -co.B23 * s, co.B14 * c], axis=-1)
    B[..., 3, :] = np.stack([co.B21 * c, co.B12 * s, co.B23 * c, co.B14 * s], axis=-1)
    B[..., 5, :] = co.b3
    return B


def error_matrices(th: np.ndarray, co: Coefficients) -> tuple[np.ndarray, np.ndarray]:
    """``(A(theta), B(theta))`` of the error model (13) at parameters ``th`` of shape ``(..., 5)``."""
    th = np.asarray(th, dtype=float)
    return (state_matrix(th[..., 0], th[..., 1], th[..., 2], co),
            input_matrix_lpv(th[..., 3], th[..., 4], co))


def theta_box(co: Coefficients, *, omega_max: float | None = None) -> Box:
    """Bounds of ``th1, th2, th3`` (Section 5).

    ``th1 in [min(A11, A22), max(A11, A22)]``; ``th2, th3 in
    [-|A11 - A22| / 2 - omega_max, |A11 - A22| / 2 + omega_max]``, since
    ``max_theta (A11 - A22) sin cos = |A11 - A22| / 2``. The default
    ``omega_max`` is the saturation bound :attr:`Coefficients.omega_bar`.
    """
    w = co.omega_bar if omega_max is None else float(omega_max)
    half = abs(co.A11 - co.A22) / 2.0
    lo1, hi1 = min(co.A11, co.A22), max(co.A11, co.A22)
    if hi1 == lo1:  # an isotropic robot: th1 is constant; keep a non-degenerate box
        lo1, hi1 = lo1 - 1e-9, hi1 + 1e-9
    return Box(np.array([lo1, -half - w, -half - w]), np.array([hi1, half + w, half + w]))


def polytopic_system(co: Coefficients, box: Box, partition: CirclePartition) -> SwitchingPolytopicSystem:
    """Vertex systems (41)-(42): ``A`` at the box corners, ``B`` at each region's polygon vertices."""
    corners = box.vertices()
    A_vertices = state_matrix(corners[:, 0], corners[:, 1], corners[:, 2], co)
    regions = []
    for sector in partition.sectors:
        poly = sector.polygon.vertices
        regions.append(PolytopicRegion(A_vertices, input_matrix_lpv(poly[:, 0], poly[:, 1], co)))
    return SwitchingPolytopicSystem(tuple(regions))
