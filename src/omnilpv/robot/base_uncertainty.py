"""Parameter uncertainty of any base: a robot of a Table 1 box changes its model ``nu' = P nu + Bb u + K sign(nu)``
through ten factors (back-EMF, force per volt, the two inverse inertias, the three viscous and the three Coulomb
frictions), and the model is multi-affine in them, so the corners of the factor box bound every LMI and every
mismatch. Derivation: docs/theory/wheel-layouts.md, "Robust designs of a base".
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .model import BaseModel, base_model, wheel_coefficients, wheel_matrices
from .params import RobotParams

__all__ = [
    "BASE_UNCERTAIN_PARAMETERS",
    "BASE_FACTORS",
    "BASE_DEVIATIONS",
    "base_factors",
    "BaseParts",
    "base_parts",
    "distinct_corners",
    "interval_ends",
    "base_mismatch_directions",
    "check_base_widths",
    "factors_between",
    "in_hull",
]

#: Table 1 parameters a base's box may name: its geometry is its wheel list (``d`` is the paper ring's lever arm).
BASE_UNCERTAIN_PARAMETERS = ("Kt", "l", "r", "R", "M", "J", "Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw")
#: The factors of a base's model: back-EMF ``f_e = k_e / k_e0``, force per volt ``f_u = k_u / k_u0``, inverse
#: inertias ``g_M = M0 / M``, ``g_J = J0 / J``, and each friction over its nominal value.
BASE_FACTORS = ("f_e", "f_u", "g_M", "g_J", "f_Bv", "f_Bvn", "f_Bw", "f_Cv", "f_Cvn", "f_Cw")
#: The model's deviations from the nominal one, linear in which is the feedforward's mismatch: the entries of
#: ``dP`` (translation block symmetric), the input scalings less one, and ``dK``.
BASE_DEVIATIONS = ("P00", "P01", "P11", "P02", "P12", "P20", "P21", "P22", "lambda-1", "lambda3-1", "K0", "K1", "K2")


def base_factors(parameter_factors: Mapping[str, float]) -> np.ndarray:
    """The ten :data:`BASE_FACTORS` of a robot whose Table 1 parameters are the nominal ones times these
    factors (a name left out: 1). Every wheel's ``Kt, l, r, R`` scale together, so the factors are common to all
    wheels: ``k_e = (Kt l / r)^2 / R``, ``k_u = l Kt / (r R)``."""
    f = {k: float(parameter_factors.get(k, 1.0)) for k in BASE_UNCERTAIN_PARAMETERS}
    torque = f["Kt"] * f["l"] / f["r"]
    return np.array(
        [
            torque**2 / f["R"],
            torque / f["R"],
            1.0 / f["M"],
            1.0 / f["J"],
            f["Bv"],
            f["Bvn"],
            f["Bw"],
            f["Cv"],
            f["Cvn"],
            f["Cw"],
        ]
    )


@dataclass(frozen=True, eq=False)
class BaseParts:
    """The nominal base split into what the factors scale: the back-EMF drag ``De`` (3 x 3, symmetric), the
    viscous frictions ``Dv`` and Coulomb frictions ``C`` (front, normal, rotation), the inertias ``(M, M, J)``,
    and the nominal :class:`~omnilpv.robot.model.BaseModel`."""

    De: np.ndarray
    Dv: np.ndarray
    C: np.ndarray
    inertia: np.ndarray
    model: BaseModel

    def deviations(self, factors: np.ndarray) -> np.ndarray:
        """The :data:`BASE_DEVIATIONS` at factor vectors ``(..., 10)``, shape ``(..., 13)``: with ``g = (g_M, g_M,
        g_J)``, ``dP_ik = -((g_i f_e - 1) De_ik + delta_ik (g_i f_Bi - 1) Dv_i) / m_i``, ``lambda = g_M f_u``,
        ``lambda3 = g_J f_u`` and ``dK_i = -(g_i f_Ci - 1) C_i / m_i``: multi-affine in the factors."""
        v = np.asarray(factors, dtype=float)
        f_e, f_u, g_M, g_J = v[..., 0], v[..., 1], v[..., 2], v[..., 3]
        g = np.stack([g_M, g_M, g_J], axis=-1)
        emf = (g * f_e[..., None] - 1.0)[..., :, None] * self.De / self.inertia[:, None]  # rows i of -dP, emf part
        viscous = (g * v[..., 4:7] - 1.0) * self.Dv / self.inertia
        dP = -emf
        dP[..., [0, 1, 2], [0, 1, 2]] -= viscous
        dK = -(g * v[..., 7:10] - 1.0) * self.C / self.inertia
        return np.concatenate(
            [
                dP[..., [0, 0, 1, 0, 1, 2, 2, 2], [0, 1, 1, 2, 2, 0, 1, 2]],
                (g_M * f_u - 1.0)[..., None],
                (g_J * f_u - 1.0)[..., None],
                dK,
            ],
            axis=-1,
        )


def base_parts(params: RobotParams) -> BaseParts:
    """:class:`BaseParts` of a robot (its model :func:`~omnilpv.robot.model.base_model`); an off-diagonal
    back-EMF entry that the model rounds to zero (``cos 90 deg``) is zero here too."""
    model = base_model(params)
    _, drag = wheel_matrices(params)
    De = 0.5 * (drag + drag.T)
    off = ~np.eye(3, dtype=bool)
    De = np.where(off & (model.P == 0.0), 0.0, De) + 0.0
    return BaseParts(
        De=De,
        Dv=np.array([params.Bv, params.Bvn, params.Bw]),
        C=np.array([params.Cv, params.Cvn, params.Cw]),
        inertia=np.array([params.M, params.M, params.J]),
        model=model,
    )


def interval_ends(lo: float, hi: float) -> tuple[float, ...]:
    """The distinct ends of an interval (one value when it is degenerate)."""
    return (lo,) if hi - lo <= 1e-15 * max(1.0, abs(lo), abs(hi)) else (lo, hi)


def distinct_corners(lower: np.ndarray, upper: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """Every corner of the box ``lower .. upper``, an axis of no width at its one value and one outside ``keep`` at
    the nominal 1 (:func:`interval_ends`): shape ``(C, k)``."""
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    keep = np.ones(lower.shape, dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    axes = [interval_ends(lo, hi) if k else (1.0,) for lo, hi, k in zip(lower, upper, keep, strict=True)]
    return np.array(list(itertools.product(*axes)))


def base_mismatch_directions(
    model: BaseModel, theta: np.ndarray, omega: np.ndarray, signs: np.ndarray, dp: np.ndarray, ddp: np.ndarray
) -> np.ndarray:
    """``G`` with ``w_v = -G d`` (rows ``vx', vy', omega'``; ``d`` the :data:`BASE_DEVIATIONS`), shape ``(S, 13)``
    per row: ``(S, 3, 13)``.

    The mismatch of the nominal feedforward is ``w = -(T dP T^T dp + T (dK * s) + (S - I) beta)``: ``T`` the body
    frame at the robot's heading ``theta``, ``s`` its velocity signs ``(S, 3)`` (front, normal, rotation), ``S =
    diag(lambda, lambda, lambda3)`` and ``beta`` the feedforward's desired accelerations, at the robot's state
    with the desired rates ``dp``, ``ddp`` ``(S, 3)`` (the reference follows them).
    """
    s, c = np.sin(theta), np.cos(theta)
    nu = np.stack([c * dp[:, 0] + s * dp[:, 1], -s * dp[:, 0] + c * dp[:, 1], dp[:, 2]], axis=-1)  # body rates
    q = np.zeros((6, theta.size))  # the robot's state: its heading, and velocities of the signs (Coulomb terms)
    q[1] = 1e-3 * (signs[:, 0] * c - signs[:, 1] * s)
    q[3] = 1e-3 * (signs[:, 0] * s + signs[:, 1] * c)
    q[4], q[5] = theta, 1e-3 * signs[:, 2]
    beta = ddp.T - model.accelerations(q, dp.T, np.zeros((model.n_wheels, theta.size)))
    if model.structure == "paper":  # the omega x v term at the robot's own omega, not the sign's
        beta[0] += (omega - q[5]) * dp[:, 1]
        beta[1] -= (omega - q[5]) * dp[:, 0]
    zero = np.zeros_like(theta)
    frame = np.stack(  # T e_i (S, 3) for i = front, normal, rotation
        [np.stack([c, s, zero], -1), np.stack([-s, c, zero], -1), np.stack([zero, zero, zero + 1.0], -1)], axis=1
    )
    G = np.zeros((theta.size, 3, 13))
    for col, (i, k) in enumerate(((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 0), (2, 1), (2, 2))):
        G[:, :, col] = frame[:, i] * nu[:, k, None]
        if (i, k) == (0, 1):  # the symmetric translation entry acts twice: dP01 = dP10
            G[:, :, col] += frame[:, 1] * nu[:, 0, None]
    G[:, :2, 8] = beta[:2].T
    G[:, 2, 9] = beta[2]
    for i in range(3):
        G[:, :, 10 + i] = frame[:, i] * signs[:, i, None]
    return G


def check_base_widths(names: tuple[str, ...], source: str) -> None:
    """Refuse names a base's box cannot take, saying what it takes."""
    refused = [k for k in names if k not in BASE_UNCERTAIN_PARAMETERS]
    if refused:
        raise ConfigError(
            f"{source}: {', '.join(map(repr, refused))} cannot be uncertain on a base of its own: its box takes the "
            f"Table 1 parameters {', '.join(BASE_UNCERTAIN_PARAMETERS)} (its geometry is its wheel list, and the "
            "lumped coefficients A11 ... K33 describe only the paper's ring with the paper's structure)"
        )


def factors_between(nominal: RobotParams, robot: RobotParams, *, rtol: float = 1e-9) -> np.ndarray | None:
    """The :data:`BASE_FACTORS` that turn ``nominal`` into ``robot``, or ``None`` where no factors do: another
    structure or wheel geometry, wheels whose motors changed by different factors, or a friction that the nominal
    robot does not have."""
    if robot.structure != nominal.structure or robot.n_wheels != nominal.n_wheels:
        return None
    if not np.allclose(
        robot.wheels.G, nominal.wheels.G, rtol=rtol, atol=rtol * float(np.max(np.abs(nominal.wheels.G)))
    ):
        return None
    ratios = []
    for a, b in zip(wheel_coefficients(robot, robot.wheels), wheel_coefficients(nominal, nominal.wheels), strict=True):
        r = a / b
        if not np.allclose(r, r[0], rtol=rtol, atol=0.0):
            return None
        ratios.append(float(r[0]))
    k_u, k_e = ratios
    friction = []
    for name in ("Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw"):
        n, t = getattr(nominal, name), getattr(robot, name)
        if n == 0.0:
            if t != 0.0:
                return None
            friction.append(1.0)
        else:
            friction.append(t / n)
    return np.array([k_e, k_u, nominal.M / robot.M, nominal.J / robot.J, *friction])


def in_hull(points: np.ndarray, targets: np.ndarray) -> bool:
    """Whether every row of ``targets`` ``(T, k)`` is a convex combination of the rows of ``points`` ``(P, k)``
    (a feasibility linear program each, to a tolerance relative to the points' size)."""
    from scipy.optimize import linprog

    points, targets = np.atleast_2d(points), np.atleast_2d(targets)
    scale = max(float(np.max(np.abs(points))), 1e-300)
    A_eq = np.vstack([points.T / scale, np.ones(len(points))])
    for target in targets:
        found = linprog(
            np.zeros(len(points)),
            A_eq=A_eq,
            b_eq=np.append(target / scale, 1.0),
            bounds=(0.0, None),
            method="highs",
        )
        if found.status != 0:
            return False
    return True
