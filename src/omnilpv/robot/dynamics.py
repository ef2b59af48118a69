"""The model a rigid body obeys, for any wheel layout: ``dynamics(params, q, u) -> q'``, vectorised.
With the rim-speed matrix ``G`` of :class:`~omnilpv.robot.geometry.WheelLayout` and the body twist
``nu = (R(theta)^T v, omega)``, the wheels' generalized force is ``G (k_u u) - G diag(k_e) G^T nu``
(``k_u = l Kt / (r R)``, ``k_e = (Kt l / r)^2 / R`` per wheel); friction acts along the body axes as in the
paper. ``structure="rigid"`` is Newton's law in the world frame; ``structure="paper"`` adds the
``omega x v`` term of the paper's equations (2) and (4). The derivation is in ``docs/theory/wheel-layouts.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ConfigError
from .geometry import WheelLayout
from .model import coulomb_sign, wheel_coefficients
from .params import STRUCTURES, RobotParams

__all__ = ["STRUCTURES", "dynamics", "wheel_coefficients"]


def _check(params: Any, q: Any, u: Any, layout: Any, structure: Any) -> tuple[WheelLayout, str, np.ndarray, np.ndarray]:
    if not isinstance(params, RobotParams):
        raise ConfigError(f"params must be RobotParams, got {type(params).__name__}")
    layout = params.wheels if layout is None else layout
    structure = params.structure if structure is None else structure
    if not isinstance(layout, WheelLayout):
        raise ConfigError(f"layout must be a WheelLayout or None (the paper's ring), got {type(layout).__name__}")
    if structure not in STRUCTURES:
        raise ConfigError(f"structure must be one of {', '.join(map(repr, STRUCTURES))}, got {structure!r}")
    q = np.asarray(q, dtype=float)
    u = np.asarray(u, dtype=float)
    if q.shape[-1:] != (6,):
        raise ConfigError(f"q must have 6 states (x, vx, y, vy, theta, omega) on its last axis, got shape {q.shape}")
    if u.shape[-1:] != (layout.n_wheels,):
        raise ConfigError(f"u must have {layout.n_wheels} voltages (one per wheel) on its last axis, got {u.shape}")
    return layout, structure, q, u


def dynamics(
    params: RobotParams,
    q: Any,
    u: Any,
    *,
    layout: WheelLayout | None = None,
    structure: str | None = None,
) -> np.ndarray:
    """The state derivative ``q' = f(q, u)`` of an omnidirectional base, over any leading axes.

    Parameters
    ----------
    params : RobotParams
        Mass, inertia, motor and friction parameters.
    q : array_like, shape (..., 6)
        ``(x, vx, y, vy, theta, omega)`` in the world frame.
    u : array_like, shape (..., N)
        Motor voltages, one per wheel, in the layout's order.
    layout : WheelLayout, optional
        The wheels; ``None`` is the robot's own (:attr:`RobotParams.wheels`: the paper's ring of four at
        lever arm ``params.d`` unless it has wheels of its own).
    structure : {"paper", "rigid"}, optional
        ``"paper"`` reproduces equations (1)-(6) (including their ``omega x v`` term); ``"rigid"`` is the
        rigid body; ``None`` is the robot's own (:attr:`RobotParams.structure`).

    Returns
    -------
    numpy.ndarray, shape broadcast of (..., 6)
    """
    layout, structure, q, u = _check(params, q, u, layout, structure)
    G = layout.G
    k_u, k_e = wheel_coefficients(params, layout)
    theta, omega = q[..., 4], q[..., 5]
    s, c = np.sin(theta), np.cos(theta)
    vx, vy = q[..., 1], q[..., 3]
    front, normal = c * vx + s * vy, -s * vx + c * vy  # body-frame velocity
    nu = np.stack(np.broadcast_arrays(front, normal, omega), axis=-1)
    rim = nu @ G  # (..., N): the wheels' rim speeds
    wrench = (u * k_u - rim * k_e) @ G.T  # (..., 3): body force x, y and torque from the motors
    fx = wrench[..., 0] - params.Bv * front - params.Cv * coulomb_sign(front)
    fy = wrench[..., 1] - params.Bvn * normal - params.Cvn * coulomb_sign(normal)
    torque = wrench[..., 2] - params.Bw * omega - params.Cw * coulomb_sign(omega)
    ax = (c * fx - s * fy) / params.M
    ay = (s * fx + c * fy) / params.M
    if structure == "paper":  # the published (2), (4): a body-frame law without its Coriolis term
        ax = ax - omega * vy
        ay = ay + omega * vx
    out = np.stack(np.broadcast_arrays(vx, ax, vy, ay, omega, torque / params.J), axis=-1)
    return out
