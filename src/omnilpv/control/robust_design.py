"""Robust designs: certified for every robot in a parameter box, with a promise in numbers; the mismatch of the
nominal feedforward enters the error dynamics in the closed-loop matrix and as a bounded exogenous term, and an
invariant set with the S-procedure gives: for every robot in the box, from every error in ``E``, the error enters
``F`` within ``T`` and stays there, which :func:`certify_uncertainty` re-derives from the file's numbers
(derivation: docs/theory/certificates.md, "The robust promise").
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from ..errors import CertificateError, ConfigError, InfeasibleDesignError, SolverError
from ..lpv.certificate import FrozenSamples, certify, check_fields, file_array, verify_claims
from ..lpv.lmiregion import LMIRegion
from ..lpv.polytope import Box
from ..lpv.regions import CirclePartition
from ..lpv.robust import (
    UncertainSwitchingSystem,
    certify_robust,
    invariant_set_max_scale,
    synthesize_invariant_set,
    vertex_closed_loops,
)
from ..lpv.sampled import SampledDataCertificate, sampled_data_certificate
from ..robot.base_uncertainty import (
    base_mismatch_directions,
    base_parts,
    distinct_corners,
    factors_between,
    in_hull,
)
from ..robot.errormodel import (
    ParameterUncertainty,
    base_true_error_matrices,
    base_uncertain_system,
    base_vertex_weights,
    box_omega,
    coefficients_from_vector,
    lpv_box_omega,
    lpv_coordinates,
    lpv_input_matrix,
    polytopic_system,
    true_error_matrices,
    uncertain_system,
)
from ..robot.feasibility import feedforward_model, feedforward_peaks
from ..robot.model import BaseModel, base_model, velocity_accelerations
from ..robot.params import Coefficients, RobotParams
from ..robot.trajectory import Trajectory
from ..robot.trajectory_io import trajectory_from_dict
from ..validate import count, number

__all__ = [
    "ENTRY_FACTOR",
    "N_ROBOTS",
    "mismatch_directions",
    "mismatch_bound",
    "mismatch_use",
    "feedforward_samples",
    "attraction_level",
    "invariant_promise",
    "promise_text",
    "robust_invariant_design",
    "certify_uncertainty",
    "sample_robot_coefficients",
    "frozen_robot_samples",
    "sampled_data",
    "largest_promise_scale",
    "parameter_scale_within",
    "certify_lyapunov",
    "coefficient_box",
    "rebuild_trajectory",
    "promise_statement",
    "verify_promise",
    "check_stored_promise",
    "section_uncertainty",
    "checked_mismatch_use",
    "robust_system",
    "frozen_box_samples",
    "box_spin_of",
    "vertex_attraction_level",
    "check_vertex_cover",
]

#: ``F`` is this many times the ultimate bound (radius in ``sqrt(e^T X^-1 e)``): entry takes finite time.
ENTRY_FACTOR = 1.25
#: Robots sampled by the independent check (box corners first, then uniform inside).
N_ROBOTS = 2000
#: Frozen (heading, angular speed) points per sampled robot.
POINTS_PER_ROBOT = 16
#: Share of the largest admissible E kept back, so the check can demand strict inequalities.
SAFETY = 0.999
#: Samples of the trajectory per second for the feedforward and the mismatch.
SAMPLE_RATE = 20.0
#: The smallest mismatch a base's bound ``Q`` takes along an axis [m/s^2, rad/s^2]: below it, rounding.
_MISMATCH_FLOOR = 1e-4


def feedforward_samples(trajectory: Trajectory, *, duration: float, rate: float = SAMPLE_RATE) -> dict[str, Any]:
    """The trajectory sampled for the budget and the mismatch: ``t``, ``p``, ``dp``, ``ddp`` as lists.

    A pure function of the trajectory and the duration: the independent check recomputes them
    from the trajectory a design file names (older files also stored them; they must be these).
    """
    t = np.linspace(0.0, duration, max(2, int(math.ceil(duration * rate)) + 1))
    p, dp, ddp = trajectory.evaluate(t)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(dp)) and np.all(np.isfinite(ddp))):
        raise ConfigError("trajectory: its derivatives are not finite on the design's time grid")
    return {"t": t.tolist(), "p": p.tolist(), "dp": dp.tolist(), "ddp": ddp.tolist()}


def _samples_arrays(samples: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t, p, dp, ddp = (np.asarray(samples[k], dtype=float) for k in ("t", "p", "dp", "ddp"))
    if (
        t.ndim != 1
        or p.shape != (3, t.size)
        or dp.shape != p.shape
        or ddp.shape != p.shape
        or not all(np.all(np.isfinite(a)) for a in (t, p, dp, ddp))
    ):
        raise ValueError("feedforward samples must be finite arrays t (N,), p, dp, ddp (3, N)")
    return t, p, dp, ddp


def mismatch_directions(
    theta: np.ndarray, omega: np.ndarray, signs: np.ndarray, dp: np.ndarray, ddp: np.ndarray, co: Coefficients
) -> np.ndarray:
    """``G`` with ``w_v = -G d`` (rows ``vx', vy', omega'``; ``d`` the coefficient errors), shape ``(S, 3, 8)``.

    ``theta``, ``omega`` (S,): the robot's heading and angular speed; ``signs`` (S, 3): signs of
    its front, normal and angular velocities (the Coulomb terms); ``dp``, ``ddp`` (S, 3): the
    desired rates, which the reference model follows. Columns in
    :data:`~omnilpv.robot.errormodel.UNCERTAIN_COEFFICIENTS` order.
    """
    s, c = np.sin(theta), np.cos(theta)
    front_v = c * dp[:, 0] + s * dp[:, 1]
    normal_v = -s * dp[:, 0] + c * dp[:, 1]
    # beta_ref of (25) at the robot's state, Coulomb signs set through tiny velocities of those signs
    # (the sign of omega is taken as a free +-1 next to omega itself: a superset of the states)
    q = np.zeros((theta.size, 6))
    q[:, 1] = 1e-3 * (signs[:, 0] * c - signs[:, 1] * s)
    q[:, 3] = 1e-3 * (signs[:, 0] * s + signs[:, 1] * c)
    q[:, 4], q[:, 5] = theta, 1e-3 * signs[:, 2]
    viscous_omega = np.zeros((3, theta.size))  # the omega coupling of the viscous terms at the true omega
    viscous_omega[0], viscous_omega[1] = -(omega - q[:, 5]) * dp[:, 1], (omega - q[:, 5]) * dp[:, 0]
    beta = ddp.T - velocity_accelerations(q.T, dp.T, np.zeros((4, theta.size)), co) - viscous_omega  # (3, S)
    G = np.zeros((theta.size, 3, 8))
    front_dir, normal_dir = np.stack([c, s], axis=-1), np.stack([-s, c], axis=-1)
    G[:, :2, 0] = front_v[:, None] * front_dir  # A11: viscous along the front axis
    G[:, :2, 1] = normal_v[:, None] * normal_dir  # A22: along the normal
    G[:, 2, 2] = dp[:, 2]  # A33
    G[:, :2, 3] = beta[:2].T / co.b  # b: the input gain of the translation
    G[:, 2, 4] = beta[2] / co.b3  # b3: of the rotation
    G[:, :2, 5] = signs[:, 0, None] * front_dir  # K11: Coulomb along the front axis
    G[:, :2, 6] = signs[:, 1, None] * normal_dir  # K22
    G[:, 2, 7] = signs[:, 2]  # K33
    return G


def _mismatch_grid(
    samples: dict[str, Any],
    co: Coefficients | BaseModel,
    uncertainty: ParameterUncertainty,
    *,
    heading_spread: float,
    omega_spread: float,
    n_headings: int = 9,
) -> tuple[list[np.ndarray], np.ndarray]:
    """The directions ``G`` of every (heading, omega, signs) corner of the grid, and the coefficient-error
    corners: the mismatches are ``w_v = -G d`` for every ``d`` of the corners. On a base, ``d`` are the model's
    deviations at the corners of the factor box (the mismatch is multi-affine in the factors, so its largest
    norm is at one of them; docs/theory/wheel-layouts.md)."""
    _, p, dp, ddp = _samples_arrays(samples)
    if uncertainty.base:
        parts = base_parts(uncertainty.nominal)
        corners = parts.deviations(distinct_corners(uncertainty.lower, uncertainty.upper))  # (C, 13)

        def directions_at(theta: np.ndarray, omega: np.ndarray, signs: np.ndarray) -> np.ndarray:
            return base_mismatch_directions(parts.model, theta, omega, signs, dp.T, ddp.T)

    else:
        nominal = uncertainty.center
        axes = [
            sorted({lo - c0, hi - c0})
            for lo, hi, c0 in zip(uncertainty.lower, uncertainty.upper, nominal, strict=False)
        ]
        corners = np.array(list(itertools.product(*axes)))  # (C, 8)

        def directions_at(theta: np.ndarray, omega: np.ndarray, signs: np.ndarray) -> np.ndarray:
            assert isinstance(co, Coefficients)  # the ring's box is in its coefficients
            return mismatch_directions(theta, omega, signs, dp.T, ddp.T, co)

    S = p.shape[1]
    directions = [
        directions_at(p[2] + dtheta, dp[2] + domega, np.tile(sign, (S, 1)))
        for dtheta, domega, sign in itertools.product(
            np.linspace(-heading_spread, heading_spread, n_headings),
            (-omega_spread, omega_spread),
            itertools.product((-1.0, 1.0), repeat=3),
        )
    ]
    return directions, corners


def _largest(directions: list[np.ndarray], corners: np.ndarray, weight: np.ndarray) -> float:
    """``max (W G d)_k^2`` summed over rows, over the grid and the corners: ``weight`` is ``(r, 3)``."""
    worst = 0.0
    for G in directions:
        w = np.matmul(np.einsum("ri,sik->srk", weight, G), corners.T)  # (S, r, C)
        worst = max(worst, float(np.max(np.einsum("src,src->sc", w, w))))
    return worst


def mismatch_bound(
    samples: dict[str, Any],
    co: Coefficients | BaseModel,
    uncertainty: ParameterUncertainty,
    *,
    heading_spread: float,
    omega_spread: float,
) -> np.ndarray:
    """``Q`` (6 x 6, on the velocity rows) with ``w^T Q^+ w <= 1`` for every mismatch ``w`` of the grid.

    The shape is ``diag(r_xy^2, r_xy^2, r_w^2)`` (``r_xy``, ``r_w`` the largest translational and
    angular mismatch), scaled by the largest ``|w_xy|^2 / r_xy^2 + w_w^2 / r_w^2`` (at most 2):
    an ellipsoid through the worst point. ``w`` is multi-affine in the angular speed, the signs and
    the coefficient errors, so the corners of those intervals give its extreme points.
    """
    directions, corners = _mismatch_grid(
        samples, co, uncertainty, heading_spread=heading_spread, omega_spread=omega_spread
    )
    r_xy = math.sqrt(_largest(directions, corners, np.eye(3)[:2]))
    r_w = math.sqrt(_largest(directions, corners, np.eye(3)[2:]))
    # a mismatch that vanishes is rounding (J alone: the torques scale together, and w = (1 - g_J) omega_d', zero at
    # a constant rate). On a base a floor relative to the other keeps its noise from dominating the scale, and one of
    # 1e-4 m/s^2 (rad/s^2) keeps the S-procedure bounded where all of it vanishes (the ring keeps its floor, and its
    # designs their numbers)
    floor = max(_MISMATCH_FLOOR, 1e-6 * max(r_xy, r_w)) if uncertainty.base else 1e-12
    shape = np.array([max(r_xy, floor) ** 2, max(r_xy, floor) ** 2, max(r_w, floor) ** 2])
    scale = _largest(directions, corners, np.diag(1.0 / np.sqrt(shape)))
    Q = np.zeros((6, 6))
    # the ellipsoid passes through the worst point, so scale >= 1 wherever the mismatch is above the floors; where
    # all of it is below them, the floors themselves bound it (a base; the ring keeps its arithmetic)
    Q[[1, 3, 5], [1, 3, 5]] = shape * (max(scale, 1.0) if uncertainty.base else max(scale, 1e-300))
    return Q


def mismatch_use(
    samples: dict[str, Any],
    co: Coefficients | BaseModel,
    uncertainty: ParameterUncertainty,
    Q: np.ndarray,
    *,
    heading_spread: float,
    omega_spread: float,
) -> float:
    """Largest ``w^T Q^-1 w`` over the grid (must be <= 1 for ``Q`` to bound the mismatch)."""
    Q_v = Q[np.ix_([1, 3, 5], [1, 3, 5])]
    L = np.linalg.cholesky(0.5 * (Q_v + Q_v.T))
    directions, corners = _mismatch_grid(
        samples, co, uncertainty, heading_spread=heading_spread, omega_spread=omega_spread
    )
    return _largest(directions, corners, np.linalg.inv(L))  # |L^-1 w|^2 = w^T Q^-1 w


def _headroom(
    samples: dict[str, Any], co: Coefficients | BaseModel, heading_spread: float, omega_spread: float
) -> np.ndarray:
    """``u_max - max |u^r_j|`` over the samples and spreads (as :func:`~omnilpv.control.voltage_budget`)."""
    t, p, dp, ddp = _samples_arrays(samples)
    peak, _ = feedforward_peaks(
        t,
        p,
        dp,
        ddp,
        co,
        heading_offsets=np.linspace(-heading_spread, heading_spread, 9),
        omega_offsets=(-omega_spread, 0.0, omega_spread),
    )
    return co.u_max - peak


def attraction_level(closed: np.ndarray, X: np.ndarray, alpha: float, Q: np.ndarray) -> float:
    """``gamma = 1 / (alpha nu)`` with the largest ``nu`` such that ``He(A X) + alpha X + nu Q <= 0``
    for every closed loop ``A`` of the stack ``(S, n, n)``; ``inf`` when some ``He(A X) + alpha X``
    is not negative definite."""
    M = closed @ X
    M = M + np.swapaxes(M, -1, -2) + alpha * X
    vals, vecs = np.linalg.eigh(-M)
    if np.min(vals) <= 0:
        return math.inf
    # nu_max = 1 / lambda_max((-M)^-1/2 Q (-M)^-1/2), per closed loop
    root = vecs / np.sqrt(vals)[:, None, :]
    worst = float(np.max(np.linalg.eigvalsh(np.swapaxes(root, -1, -2) @ Q @ root)))
    return worst / alpha if worst > 0 else 0.0


def invariant_promise(
    X: np.ndarray,
    gains: np.ndarray,
    alpha: float,
    gamma: float,
    *,
    headroom: np.ndarray,
    heading_spread: float,
    omega_spread: float,
) -> dict[str, Any]:
    """``E``, ``F`` and ``T`` from the attraction level ``gamma`` (see the module docstring).

    Raises
    ------
    CertificateError
        When ``F`` would not lie inside ``E`` (``ENTRY_FACTOR^2 gamma >= 1``), ``E`` saturates
        or leaves the spreads.
    """
    use = float(np.max(np.einsum("rijn,nk,rijk->rij", gains, X, gains) / headroom[None, None, :] ** 2))
    spread = max(X[4, 4] / heading_spread**2, X[5, 5] / omega_spread**2)
    level_F = ENTRY_FACTOR**2 * gamma
    failed = []
    if not np.all(headroom > 0):
        failed.append(f"the feedforward leaves no voltage on wheel(s) {np.flatnonzero(headroom <= 0).tolist()}")
    if not use < 1.0:
        failed.append(f"E uses {use:.4g} of the voltage headroom (must be < 1)")
    if not spread < 1.0:
        failed.append(f"E reaches {math.sqrt(spread):.4g} of the heading and angular-speed spreads (must be < 1)")
    if not level_F < 1.0:
        failed.append(
            f"the mismatch is attracted only to e^T X^-1 e <= {gamma:.4g}, so F (level {ENTRY_FACTOR:g}^2 gamma = "
            f"{level_F:.4g}) is not inside E (level 1)"
        )
    if failed:
        raise CertificateError(
            f"no robust promise: {'; '.join(failed)}: narrow the uncertainty, slow the trajectory, or widen the spreads"
        )
    T = math.log((1.0 - gamma) / (level_F - gamma)) / alpha
    return {
        "level_E": 1.0,
        "level_F": level_F,
        "time_T_s": T,
        "attraction_level": gamma,
        "alpha": alpha,
        "headroom_V": headroom.tolist(),
        "input_use": use,
        "spread_use": math.sqrt(spread),
        "E": _extents(X, 1.0),
        "F": _extents(X, level_F),
    }


def _extents(X: np.ndarray, level: float) -> dict[str, Any]:
    """Largest error of each coordinate on ``{e^T X^-1 e <= level}`` and the position-plane semi-axes."""
    ext = np.sqrt(level * np.diag(X))
    plane = np.sqrt(level * np.linalg.eigvalsh(X[np.ix_([0, 2], [0, 2])]))
    return {
        "x_m": float(ext[0]),
        "vx_m_s": float(ext[1]),
        "y_m": float(ext[2]),
        "vy_m_s": float(ext[3]),
        "heading_rad": float(ext[4]),
        "omega_rad_s": float(ext[5]),
        "position_plane_semi_axes_m": plane.tolist(),
    }


def promise_text(info: dict[str, Any]) -> str:
    """The promise in words, for the design file and the CLI."""
    pr = info["promise"]
    widths = ", ".join(f"{k} +-{100 * v:g} %" for k, v in sorted(info["widths"].items())) or "none (nominal robot)"
    return (
        f"For every robot whose parameters lie in the box ({widths}), tracking the stored trajectory with the "
        f"reference model started on it: from every error e with e^T X^-1 e <= 1 (E: position error up to "
        f"{pr['E']['x_m']:.3g} m in x and {pr['E']['y_m']:.3g} m in y, heading {pr['E']['heading_rad']:.3g} rad, "
        f"velocity {pr['E']['vx_m_s']:.3g} m/s), the error enters e^T X^-1 e <= {pr['level_F']:.4g} (F: position "
        f"error within {pr['F']['x_m']:.3g} m in x and {pr['F']['y_m']:.3g} m in y, heading "
        f"{pr['F']['heading_rad']:.3g} rad) within T = {pr['time_T_s']:.3g} s and stays there; no wheel saturates "
        f"inside E (continuous-time loop: V' <= -{pr['alpha']:g} (V - {pr['attraction_level']:.4g}))."
    )


def sample_robot_coefficients(uncertainty: ParameterUncertainty, n: int = N_ROBOTS, *, seed: int = 0) -> np.ndarray:
    """Coefficient vectors ``(n, 8)`` of robots of the box: its corners first, then uniform inside."""
    return uncertainty.coefficient_samples(uncertainty.sample_factors(n, seed=seed))


def frozen_robot_samples(
    co: Coefficients,
    robots: np.ndarray,
    box: Box,
    partition: CirclePartition,
    *,
    omega_max: float,
    points: int = POINTS_PER_ROBOT,
    seed: int = 0,
) -> FrozenSamples:
    """Frozen error models of sampled robots at random headings and angular speeds ``|omega| <= omega_max``.

    ``A``, ``B`` are each robot's own (13); the gain coordinates and the region come from the
    nominal model the controller schedules on.
    """
    return _frozen_points(
        [
            lambda q, vector=vector: true_error_matrices(q, co, coefficients_from_vector(vector, co.u_max))
            for vector in robots
        ],
        box,
        partition,
        axes=slice(0, 3),
        omega_max=omega_max,
        points=points,
        seed=seed,
    )


def _frozen_points(
    robots: list[Any], box: Any, partition: CirclePartition, *, axes: Any, omega_max: float, points: int, seed: int
) -> FrozenSamples:
    """The frozen error models of ``robots`` (each ``q -> (A, B, theta_nominal)``) at ``points`` random headings and
    angular speeds ``|omega| <= omega_max`` each, drawn from ``seed``; ``axes`` picks the box's coordinates from
    ``theta_nominal``."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, 2.0 * np.pi, size=(len(robots), points))
    omega = rng.uniform(-omega_max, omega_max, size=(len(robots), points))
    A, B, th = [], [], []
    for k, matrices in enumerate(robots):
        q = np.zeros((points, 6))
        q[:, 4], q[:, 5] = theta[k], omega[k]
        A_k, B_k, th_k = matrices(q)
        A.append(A_k)
        B.append(B_k)
        th.append(th_k)
    return FrozenSamples(
        region=partition.regions_of(theta.ravel()),
        gamma=box.coordinates(np.concatenate(th)[:, axes]),
        A=np.concatenate(A),
        B=np.concatenate(B),
    )


#: Sizes of the error coordinates (m, m/s, m, m/s, rad, rad/s) the invariant-set LMIs are solved in.
STATE_SCALE = np.array([0.05, 0.2, 0.05, 0.2, 0.05, 0.5])


def _promise_extent(heading_spread: float, omega_spread: float) -> np.ndarray:
    """How far ``E`` may reach along each error coordinate (``inf``: unbounded)."""
    return np.array([np.inf, np.inf, np.inf, np.inf, heading_spread, omega_spread])


def largest_promise_scale(
    system: Any,
    co: Coefficients | BaseModel,
    uncertainty: ParameterUncertainty,
    samples: dict[str, Any],
    *,
    sigma: float,
    heading_spread: float,
    omega_spread: float,
    alpha: float = 2.0,
    tol: float = 0.05,
) -> tuple[float, float]:
    """The largest ``s`` such that the coefficient box shrunk by ``s`` about the nominal robot
    (:func:`~omnilpv.lpv.robust.scale_uncertainty`) still has a promise (``F`` inside ``E``:
    ``ENTRY_FACTOR^2 gamma < 1``), and its ``gamma``: a bisection on one problem built once, for a box
    that has just failed (``s = 1`` is not solved again).

    The mismatch ``w = -G d`` is linear in the coefficient errors, so its bound is ``s^2 Q``
    (:func:`~omnilpv.lpv.robust.invariant_set_max_scale`); the headroom is the nominal feedforward's.
    """
    headroom = _headroom(samples, co, heading_spread, omega_spread)  # checked by robust_invariant_design first
    Q = mismatch_bound(samples, co, uncertainty, heading_spread=heading_spread, omega_spread=omega_spread)
    return invariant_set_max_scale(
        system,
        alpha=max(alpha, 2.0 * sigma),
        headroom=np.full(headroom.size, SAFETY * np.min(headroom)),
        disturbance_bound=Q,
        level_limit=1.0 / ENTRY_FACTOR**2,
        max_extent=SAFETY * _promise_extent(heading_spread, omega_spread),
        state_scale=STATE_SCALE,
        tol=tol,
        full_box_fails=True,
    )


def parameter_scale_within(
    params: RobotParams, uncertainty: ParameterUncertainty, scale: float, *, tol: float = 1e-3
) -> float:
    """The largest ``t`` in ``[0, 1]`` whose parameter box (every width times ``t``) has its coefficient hull
    inside the coefficient box shrunk by ``scale`` about the nominal robot (bisection, NumPy only).

    The coefficients are not affine in the parameters, so the parameter box at ``t = scale`` need not
    lie inside the shrunk coefficient box; this ``t`` does (a hull only grows with ``t``). On a base the vertices
    are the model's deviations at the corners of the factor box, and the shrunk problem holds on their hull scaled
    by ``scale`` (the mismatch is linear in them): ``t``'s corners must lie in that hull (a linear program each).
    """
    if uncertainty.base:  # the LMIs hold on the hull of the deviations at the factor corners, shrunk by scale
        parts = base_parts(params)
        shrunk = scale * parts.deviations(distinct_corners(uncertainty.lower, uncertainty.upper))

        def inside(box: ParameterUncertainty) -> bool:
            return in_hull(shrunk, parts.deviations(distinct_corners(box.lower, box.upper)))

    else:
        nominal = uncertainty.center
        lower = nominal + scale * (uncertainty.lower - nominal)
        upper = nominal + scale * (uncertainty.upper - nominal)
        slack = 1e-12 * (1.0 + np.abs(nominal))

        def inside(box: ParameterUncertainty) -> bool:
            return bool(np.all(box.lower >= lower - slack) and np.all(box.upper <= upper + slack))

    widths = uncertainty.to_dict()
    lo, hi = 0.0, 1.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if inside(ParameterUncertainty(params, {k: mid * v for k, v in widths.items()})):
            lo = mid
        else:
            hi = mid
    return lo


def certify_lyapunov(design: Any) -> dict[str, Any]:
    """Check a design's ``lyapunov`` section (a condition other than the common ``X``) from its numbers alone.

    ``"dilated"`` (the only one :func:`~omnilpv.control.design` makes besides the common one): the
    extended LMI with the stored slack ``G`` and ``eps`` at every vertex of the design's polytope, in
    NumPy (:func:`~omnilpv.lpv.robust.certify_robust`). The design's ``X`` is also checked as a common
    quadratic Lyapunov matrix by the main certificate, which the extended LMI implies.
    """
    info = check_fields(
        "lyapunov",
        design.extra["lyapunov"],
        {"condition", "G", "eps", "certificate"},
        required=("condition", "G", "eps"),
    )
    condition = info["condition"]
    if condition != "dilated":
        raise CertificateError(
            f"design refused: its lyapunov section names condition {condition!r}; a design file "
            "holds 'dilated' only (the others do not fit the heading switching or the promise)"
        )
    G = file_array("lyapunov.G", info["G"], shape=(6, 6), unit="(the dilated LMI's slack, like X)")
    eps = number("lyapunov.eps", info["eps"], minimum=0.0, exclusive=True)
    system = UncertainSwitchingSystem.certain(polytopic_system(design.coefficients, design.box, design.partition))
    cert = certify_robust(
        system, LMIRegion.halfplane(design.sigma), design.X, list(design.gains), G=G, eps=eps, lyapunov="dilated"
    )
    return cert.to_dict()


def robust_invariant_design(
    system: Any,
    co: Coefficients | BaseModel,
    uncertainty: ParameterUncertainty,
    samples: dict[str, Any],
    *,
    sigma: float,
    heading_spread: float,
    omega_spread: float,
    alphas: tuple[float, ...] = (2.0,),
) -> dict[str, Any]:
    """Solve :func:`~omnilpv.lpv.robust.synthesize_invariant_set` for each ``alpha >= 2 sigma`` of ``alphas``
    and keep the one with the smallest attraction level ``gamma`` (the tightest ``F`` relative to ``E``)."""
    headroom = _headroom(samples, co, heading_spread, omega_spread)
    if np.any(headroom <= 0.05 * co.u_max):
        j = int(np.argmin(headroom))
        raise ConfigError(
            f"the feedforward leaves {headroom[j]:.3g} V of the {co.u_max:g} V on wheel {j} (worst case "
            f"over headings within {heading_spread:g} rad): too little for any feedback; slow the "
            "trajectory down"
        )
    Q = mismatch_bound(samples, co, uncertainty, heading_spread=heading_spread, omega_spread=omega_spread)
    extent = _promise_extent(heading_spread, omega_spread)
    best: dict[str, Any] | None = None
    elapsed, last = 0.0, ""
    for alpha in sorted({max(a, 2.0 * sigma) for a in alphas}):
        try:
            # one headroom for every wheel (the smallest): the quarter-turn relabelling of the wheels then
            # maps region onto region and one quadrant is solved instead of four
            solution, gamma = synthesize_invariant_set(
                system,
                alpha=alpha,
                headroom=np.full(headroom.size, SAFETY * np.min(headroom)),
                disturbance_bound=Q,
                max_extent=SAFETY * extent,
                state_scale=STATE_SCALE,
            )
        except (InfeasibleDesignError, SolverError) as exc:
            last = str(exc)
            continue
        elapsed += solution.solve_time_s
        if best is None or gamma < best["gamma"]:
            best = {"solution": solution, "gamma": gamma, "alpha": alpha}
    if best is None:
        raise InfeasibleDesignError(
            f"the robust invariant-set LMIs are infeasible for every alpha in {alphas} ({last})"
        )
    best.update({"Q": Q, "headroom": headroom, "solve_time_s": elapsed})
    return best


#: Fields of a design file's ``uncertainty`` section. Inputs: ``widths``, ``lyapunov``, ``seed``, ``trajectory``,
#: ``duration_s``, the spreads, ``Q`` and ``promise.alpha``; everything else in ``promise`` and
#: ``coefficient_box`` is recomputed on load and compared; ``feedforward_samples`` (recomputed from the
#: trajectory), ``n_vertex_lmis`` and ``solve_time_s`` are read from older files only, and dropped.
UNCERTAINTY_FIELDS = frozenset(
    {
        "widths",
        "lyapunov",
        "seed",
        "trajectory",
        "duration_s",
        "heading_spread_rad",
        "omega_spread_rad_s",
        "Q",
        "promise",
        "coefficient_box",
        "certificate",
        *("feedforward_samples", "n_vertex_lmis", "solve_time_s"),
    }
)
#: Fields of older files that are not claims (provenance, or recomputed from the trajectory): dropped on load.
LEGACY_FIELDS = ("feedforward_samples", "n_vertex_lmis", "solve_time_s")
#: Fields of a stored promise: ``alpha`` (an input) and what :func:`invariant_promise` recomputes.
PROMISE_FIELDS = frozenset(
    {
        "level_E",
        "level_F",
        "time_T_s",
        "attraction_level",
        "alpha",
        "headroom_V",
        "input_use",
        "spread_use",
        "E",
        "F",
        "statement",
    }
)


def coefficient_box(uncertainty: ParameterUncertainty) -> dict[str, Any]:
    """The coefficient box of the parameter box, as a design file states it (recomputed on load)."""
    return {
        "names": list(uncertainty.box_names),
        "lower": uncertainty.lower.tolist(),
        "upper": uncertainty.upper.tolist(),
    }


def rebuild_trajectory(where: str, description: Any) -> Trajectory:
    """The trajectory a design file's section names (:func:`~omnilpv.robot.trajectory_io.trajectory_from_dict`);
    :class:`CertificateError` when it cannot be rebuilt, since then nothing of the section can be re-derived."""
    try:
        return trajectory_from_dict(description)
    except ConfigError as exc:
        raise CertificateError(
            f"{where}: its trajectory cannot be rebuilt to recompute what the design was made for ({exc}); "
            "give the trajectory's file where the design names it, or redesign"
        ) from None


#: What a base's promise says it does not cover (docs/theory/wheel-layouts.md, "Robust designs of a base").
STICKING = (
    " Not covered: a velocity of the robot that stops at zero and sticks there, held by its Coulomb friction "
    "(the error model is exact while each velocity has a sign)."
)


def promise_statement(
    widths: dict[str, float], promise: dict[str, Any], *, saturating: bool = False, base: bool = False
) -> str:
    """The promise in words (:func:`promise_text`); ``saturating``: the wheels may saturate inside ``E``
    (a saturation-allowing design, whose sector condition holds on all of it); ``base``: a base of its own, whose
    words also say what the promise does not cover (:data:`STICKING`)."""
    text = promise_text({"widths": widths, "promise": promise}) + (STICKING if base else "")
    if saturating:
        said = "no wheel saturates inside E"
        if said not in text:
            raise RuntimeError("promise_text changed its wording: update promise_statement")
        text = text.replace(
            said, "the wheels may saturate inside E (the dead-zone sector condition holds on all of it)"
        )
    return text


def check_stored_promise(
    where: str,
    stored: Any,
    X: np.ndarray,
    gains: np.ndarray,
    widths: dict[str, float],
    *,
    heading_spread: float,
    omega_spread: float,
    saturating: bool = False,
    base: bool = False,
) -> None:
    """The stored promise must be its own consequence (cheap, before anything is recomputed): ``E``, ``F``,
    ``T``, the input and spread use and the words follow from ``X``, the gains and the stored ``alpha``,
    attraction level and headroom (:func:`invariant_promise`). :func:`verify_promise` then compares those
    three with their recomputation."""
    check_fields(where, stored, PROMISE_FIELDS, required=("alpha", "attraction_level", "headroom_V"))
    alpha = number(f"{where}.alpha", stored["alpha"], minimum=0.0, exclusive=True)
    gamma = number(f"{where}.attraction_level", stored["attraction_level"], minimum=0.0, exclusive=True)
    headroom = file_array(f"{where}.headroom_V", stored["headroom_V"], shape=(np.shape(gains)[2],), unit="V")
    own = invariant_promise(
        X, gains, alpha, gamma, headroom=headroom, heading_spread=heading_spread, omega_spread=omega_spread
    )  # raises when the stored numbers make no promise
    numbers = {k: v for k, v in stored.items() if k != "statement"}
    verify_claims(where, numbers, own, basis="its own X, gains, alpha, attraction level and headroom give")
    if "statement" in stored:
        # the words of the stored numbers (to CLAIM_RTOL: a digit of a file written before the promise was
        # stored as recomputed may round the other way, so the words of the exact ones pass too)
        texts = {
            promise_statement(widths, values, saturating=saturating, base=said)
            for values in ({**own, **numbers}, own)
            for said in {base, False}  # a base's file written before its words said what is not covered
        }
        if stored["statement"] not in texts:
            raise CertificateError(
                f"{where}.statement is not the promise's numbers in words (it reads "
                f"{str(stored['statement'])[:90]!r}...; the numbers say {min(texts)[:90]!r}...): the file was "
                "edited; redesign with `omnilpv design` instead of editing a design file"
            )


def verify_promise(
    where: str,
    stored: dict[str, Any],
    fresh: dict[str, Any],
    widths: dict[str, float],
    *,
    saturating: bool = False,
    base: bool = False,
) -> dict[str, Any]:
    """Compare a stored promise (checked by :func:`check_stored_promise`) with its recomputation ``fresh``
    (numbers to ``CLAIM_RTOL``); returns ``fresh`` with its words, which replaces the stored one."""
    # what the rest follows from first (alpha is an input, equal by construction), then the rest
    verify_claims(where, {k: stored[k] for k in ("alpha", "attraction_level", "headroom_V")}, fresh)
    verify_claims(where, {k: v for k, v in stored.items() if k != "statement"}, fresh)
    return {**fresh, "statement": promise_statement(widths, fresh, saturating=saturating, base=base)}


def section_uncertainty(where: str, params: RobotParams, widths: Any) -> ParameterUncertainty:
    """The parameter box of a section (names and widths checked); a box of no width is refused."""
    uncertainty = ParameterUncertainty(params, widths, source=where)
    if uncertainty.is_nominal:
        raise ConfigError(f"{where} has no width > 0: a robust section needs an uncertainty box")
    return uncertainty


def certify_uncertainty(design: Any) -> dict[str, Any]:
    """Check a design's ``uncertainty`` section from its inputs alone; raise :class:`CertificateError`.

    0. the trajectory is rebuilt from its description and sampled again (older files' stored samples
       must be those);
    1. ``Q`` bounds the mismatch recomputed on those samples (``w^T Q^-1 w <= 1``);
    2. at every vertex of scheduling x uncertainty, ``He(A_cl X) + alpha X + nu Q <= 0``: the largest
       such ``nu`` is recomputed, and with it the attraction level ``gamma``;
    3. 2,000 sampled robots of the box (corners and interior), 16 frozen points each: every
       closed-loop eigenvalue in ``Re z < -alpha/2`` and the same inequality with the same ``nu``;
    4. the headroom and the spreads on ``E``; the promise (``E``, ``F``, ``T``, their extents and the
       words) is recomputed from ``gamma`` and must be the stored one (:func:`verify_promise`), which
       it then replaces in the section, as does the recomputed coefficient box;
    5. the polytope covers ``|omega| <= max |omega_d| + omega_spread``.
    """
    info = check_fields(
        "uncertainty",
        design.extra["uncertainty"],
        UNCERTAINTY_FIELDS,
        required=("widths", "trajectory", "duration_s", "heading_spread_rad", "omega_spread_rad_s", "Q", "promise"),
    )
    if info.get("lyapunov", "common") != "common":
        raise ConfigError(
            f"uncertainty.lyapunov must be 'common' (the promise needs one common X), got {info['lyapunov']!r}"
        )
    params: RobotParams = design.params
    co = feedforward_model(params)
    uncertainty = section_uncertainty("uncertainty.widths", params, info["widths"])
    seed = count("uncertainty.seed", info.get("seed", 0), minimum=0, maximum=2**32 - 1)
    heading_spread = number("uncertainty.heading_spread_rad", info["heading_spread_rad"], minimum=0.0, exclusive=True)
    omega_spread = number("uncertainty.omega_spread_rad_s", info["omega_spread_rad_s"], minimum=0.0, exclusive=True)
    duration = number("uncertainty.duration_s", info["duration_s"], minimum=0.0, exclusive=True, maximum=1e5, unit="s")
    stored_promise = check_fields("uncertainty.promise", info["promise"], PROMISE_FIELDS, required=("alpha",))
    alpha = number("uncertainty.promise.alpha", stored_promise["alpha"], minimum=0.0, exclusive=True)
    Q = file_array("uncertainty.Q", info["Q"], shape=(6, 6), unit="(m/s^2)^2, (rad/s^2)^2")
    widths = uncertainty.to_dict()
    if "coefficient_box" in info:
        verify_claims("uncertainty.coefficient_box", info["coefficient_box"], coefficient_box(uncertainty))
    check_stored_promise(
        "uncertainty.promise",
        stored_promise,
        design.X,
        design.gains,
        widths,
        heading_spread=heading_spread,
        omega_spread=omega_spread,
        base=uncertainty.base,
    )
    ff = feedforward_samples(rebuild_trajectory("uncertainty", info["trajectory"]), duration=duration)
    if "feedforward_samples" in info:  # an older file: its samples must be the trajectory's
        verify_claims("uncertainty.feedforward_samples", info["feedforward_samples"], ff)
    omega_box = box_spin_of(params, design.box, ff, omega_spread, where="robust design")
    w_use = checked_mismatch_use("uncertainty.Q", ff, co, uncertainty, Q, heading_spread, omega_spread)
    region = LMIRegion.halfplane(design.sigma)
    system = robust_system(params, design.box, design.partition, uncertainty)
    check_vertex_cover(
        params, uncertainty, system, design.box, omega_max=omega_box, seed=seed, where="robust design refused"
    )
    vertex = certify_robust(system, region, design.X, list(design.gains))
    open_loop, feedback = _vertex_stacks(system, design.gains)
    closed = open_loop + feedback
    gamma = attraction_level(closed, design.X, alpha, Q)
    if not math.isfinite(gamma):
        raise CertificateError(
            f"robust design refused: He(A_cl X) + {alpha:g} X is not negative definite at some vertex of "
            "scheduling x uncertainty, so V does not decay at the promise's rate alpha"
        )
    # the stored claims first (a cheap refusal of an edited file), then the 2,000 sampled robots
    fresh = invariant_promise(
        design.X,
        design.gains,
        alpha,
        gamma,
        headroom=_headroom(ff, co, heading_spread, omega_spread),
        heading_spread=heading_spread,
        omega_spread=omega_spread,
    )  # raises when E saturates, leaves a spread, or F is not inside E
    info["promise"] = verify_promise("uncertainty.promise", stored_promise, fresh, widths, base=uncertainty.base)
    info["coefficient_box"] = coefficient_box(uncertainty)
    for name in LEGACY_FIELDS:
        info.pop(name, None)
    frozen = frozen_box_samples(params, uncertainty, design.box, design.partition, omega_max=omega_box, seed=seed)
    sampled = certify(
        robust_system(params, design.box, design.partition, None).nominal,
        LMIRegion.halfplane(alpha / 2.0),
        design.X,
        list(design.gains),
        samples=frozen,
        raise_on_failure=False,
    )
    K_sched = np.einsum("si,simn->smn", frozen.gamma, np.asarray(design.gains)[frozen.region])
    gamma_sampled = attraction_level(frozen.A + frozen.B @ K_sched, design.X, alpha, Q)
    if not (sampled.max_sampled_pole_margin < 0 and sampled.max_sampled_lyapunov < 0 and gamma_sampled <= gamma):
        raise CertificateError(
            f"robust design refused: on {N_ROBOTS} sampled robots a frozen closed loop has an eigenvalue margin "
            f"{sampled.max_sampled_pole_margin:.3g} or Lyapunov margin {sampled.max_sampled_lyapunov:.3g} (must be "
            f"< 0 for Re z < {-alpha / 2:g}), or attraction level {gamma_sampled:.4g} above the vertices' {gamma:.4g}"
        )
    sampled_loop = sampled_data_certificate(open_loop, feedback, design.X, 1000.0)
    return {
        "vertex": vertex.to_dict(),
        "attraction_level": gamma,
        "mismatch_use": w_use,
        "sampled_data": sampled_loop.to_dict(),
        "input_use": fresh["input_use"],
        "spread_use": fresh["spread_use"],
        "n_robots": N_ROBOTS,
        "n_frozen_samples": sampled.n_samples,
        "max_sampled_real_part": sampled.max_sampled_real_part,
        "sampled_attraction_level": gamma_sampled,
        "max_sampled_abs_eig": sampled.max_sampled_abs_eig,
        "passed": True,
    }


def checked_mismatch_use(
    where: str,
    samples: dict[str, Any],
    co: Coefficients | BaseModel,
    uncertainty: ParameterUncertainty,
    Q: np.ndarray,
    heading_spread: float,
    omega_spread: float,
) -> float:
    """:func:`mismatch_use`, refusing a ``Q`` that does not bound the mismatch (or is not positive definite
    on the velocity rows, where the mismatch acts)."""
    Q_v = Q[np.ix_([1, 3, 5], [1, 3, 5])]
    if np.max(np.abs(Q - Q.T)) > 1e-12 * np.max(np.abs(Q)) or np.min(np.linalg.eigvalsh(Q_v)) <= 0:
        raise CertificateError(f"{where} must be symmetric and positive definite on the velocity rows (1, 3, 5)")
    w_use = mismatch_use(samples, co, uncertainty, Q, heading_spread=heading_spread, omega_spread=omega_spread)
    if not w_use <= 1.0 + 1e-9:
        raise CertificateError(
            f"{where} does not bound the mismatch of the nominal feedforward on the trajectory: w^T Q^-1 w "
            f"reaches {w_use:.4g} > 1 (recomputed on the trajectory's samples over the uncertainty box)"
        )
    return w_use


def vertex_attraction_level(system: Any, X: np.ndarray, gains: Any, alpha: float, Q: np.ndarray) -> float:
    """:func:`attraction_level` at every vertex of scheduling x uncertainty of ``system`` with ``gains``: the
    ``gamma`` the certificate derives from a design's numbers (a base's promise is written with it)."""
    open_loop, feedback = _vertex_stacks(system, gains)
    return attraction_level(open_loop + feedback, X, alpha, Q)


def _vertex_stacks(system: Any, gains: Any) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop ``A_i + dA_u`` and feedback ``T_u B_w K_i`` of every vertex, as stacks ``(S, 6, 6)``."""
    open_loop, feedback = [], []
    for reg, K in zip(system.regions, gains, strict=False):
        closed = vertex_closed_loops(reg, K)
        A = np.broadcast_to(reg.open_loops(), closed.shape)
        open_loop.append(A.reshape(-1, 6, 6))
        feedback.append((closed - A).reshape(-1, 6, 6))
    return np.concatenate(open_loop), np.concatenate(feedback)


def sampled_data(design: Any, rate_hz: float) -> SampledDataCertificate:
    """The sampled-data loop of any design at ``rate_hz`` (:mod:`omnilpv.lpv.sampled`): the proven
    contraction of ``V = e^T X^-1 e`` per sample over its whole polytope (with the uncertainty box
    of a robust design), the exact vertex discretisations, and both minimum rates."""
    widths = design.extra["uncertainty"]["widths"] if "uncertainty" in design.extra else {}
    system = robust_system(design.params, design.box, design.partition, ParameterUncertainty(design.params, widths))
    open_loop, feedback = _vertex_stacks(system, design.gains)
    return sampled_data_certificate(open_loop, feedback, design.X, rate_hz)


def robust_system(
    params: RobotParams, box: Any, partition: CirclePartition, uncertainty: ParameterUncertainty | None
) -> UncertainSwitchingSystem:
    """The vertex systems of a robot over ``box`` and ``partition`` with the mismatch of an uncertainty box (``None``:
    the nominal robot alone): :func:`~omnilpv.robot.errormodel.uncertain_system` on the paper's ring,
    :func:`~omnilpv.robot.errormodel.base_uncertain_system` on any other base."""
    if uncertainty is None:
        uncertainty = ParameterUncertainty(params, {})
    if uncertainty.base:
        return base_uncertain_system(base_parts(params), box, partition, uncertainty)
    return uncertain_system(params.coefficients(), box, partition, uncertainty)


def box_spin_of(params: RobotParams, box: Any, samples: dict[str, Any], omega_spread: float, *, where: str) -> float:
    """The angular speed the frozen robots are sampled up to: the box's (it must hold the path's ``|omega|`` plus
    the spread, which the robot may reach inside ``E``), or, for a rigid base whose box does not depend on
    ``omega``, that speed itself."""
    _, _, dp, _ = _samples_arrays(samples)
    needed = float(np.max(np.abs(dp[2]))) + omega_spread
    if params.is_paper_ring and params.structure == "paper":
        omega_box = box_omega(params.coefficients(), box)
    else:
        model = base_model(params)
        if model.structure != "paper":
            return needed
        omega_box = lpv_box_omega(model, box)
    if needed > omega_box * (1 + 1e-12):
        raise CertificateError(
            f"{where} refused: the path's |omega| plus the spread ({needed:.4g} rad/s) leaves the polytope's "
            f"{omega_box:.4g} rad/s"
        )
    return omega_box


def frozen_box_samples(
    params: RobotParams,
    uncertainty: ParameterUncertainty,
    box: Any,
    partition: CirclePartition,
    *,
    omega_max: float,
    seed: int,
) -> FrozenSamples:
    """:data:`N_ROBOTS` robots of the box (corners first), :data:`POINTS_PER_ROBOT` frozen points each: on the
    ring through their coefficients (:func:`frozen_robot_samples`); on a base each robot is built from its Table 1
    parameters (:meth:`~omnilpv.robot.errormodel.ParameterUncertainty.robot`) and its own model
    (:func:`~omnilpv.robot.model.base_model`), not from the factors the vertices were built from."""
    if not uncertainty.base:
        robots = sample_robot_coefficients(uncertainty, N_ROBOTS, seed=seed)
        return frozen_robot_samples(params.coefficients(), robots, box, partition, omega_max=omega_max, seed=seed)
    nominal = base_model(params)
    models = [base_model(uncertainty.robot(f)) for f in uncertainty.sample_factors(N_ROBOTS, seed=seed)]
    return _frozen_points(
        [lambda q, true=true: base_true_error_matrices(q, nominal, true) for true in models],
        box,
        partition,
        axes=list(lpv_coordinates(nominal)),
        omega_max=omega_max,
        points=POINTS_PER_ROBOT,
        seed=seed,
    )


#: Robots (the first of the sampled ones, corners first) and headings at which :func:`check_vertex_cover` rebuilds
#: a base's error model from its vertices.
COVER_ROBOTS, COVER_POINTS = 64, 8


def check_vertex_cover(
    params: RobotParams,
    uncertainty: ParameterUncertainty,
    system: Any,
    box: Any,
    *,
    omega_max: float,
    seed: int,
    where: str,
) -> float:
    """On a base, that the vertices hold the robots of the box: at :data:`COVER_ROBOTS` robots built from their
    Table 1 parameters, at random headings and spins, the combination of vertices with the box's weights and the
    factors' (:func:`~omnilpv.robot.errormodel.base_vertex_weights`, from the factors the robot's own parameters
    give, :func:`~omnilpv.robot.base_uncertainty.factors_between`) must be the robot's own ``A`` and ``B``
    (:func:`~omnilpv.robot.errormodel.base_true_error_matrices`), with weights that are a convex combination (the
    model is multi-affine, so weights beyond the vertices would reproduce it too). Returns the largest relative
    difference; raises :class:`CertificateError` above 1e-9. The ring's vertices are checked by its sampled robots
    alone."""
    if not uncertainty.base:
        return 0.0
    nominal = base_model(params)
    parts = base_parts(params)
    axes = list(lpv_coordinates(nominal))
    region = system.regions[0]  # every region has the same A and mismatch; B is checked at the heading itself
    rng = np.random.default_rng(seed)
    worst = 0.0
    for f in uncertainty.sample_factors(COVER_ROBOTS, seed=seed):
        robot = uncertainty.robot(f)
        factors = factors_between(params, robot)
        if factors is None:
            raise CertificateError(f"{where}: a robot of the box is not the nominal base with other factors")
        q = np.zeros((COVER_POINTS, 6))
        q[:, 4] = rng.uniform(0.0, 2.0 * np.pi, COVER_POINTS)
        q[:, 5] = rng.uniform(-omega_max, omega_max, COVER_POINTS)
        A, B, th = base_true_error_matrices(q, nominal, base_model(robot))
        alpha = box.coordinates(th[:, axes])  # (P, N)
        mu = base_vertex_weights(parts, uncertainty, np.tile(factors, (COVER_POINTS, 1)), q[:, 4])  # (P, U)
        if np.min(mu) < -1e-9:  # the multi-affine model extends beyond its vertices: the robot must lie among them
            raise CertificateError(
                f"{where}: a robot of the box has factors {np.round(factors, 6).tolist()} outside the vertices' "
                f"factor box {np.round(uncertainty.lower, 6).tolist()} .. {np.round(uncertainty.upper, 6).tolist()}"
            )
        # a base's mismatch is one stack per scheduling vertex (base_uncertain_system)
        A_vertices = np.einsum("pi,ijk->pjk", alpha, region.A) + np.einsum("pi,pu,iujk->pjk", alpha, mu, region.dA)
        B_nominal = lpv_input_matrix(np.sin(q[:, 4]), np.cos(q[:, 4]), nominal)  # (P, 6, N)
        B_vertices = np.einsum("pu,ujk,pkm->pjm", mu, region.T, B_nominal)
        worst = max(
            worst,
            float(np.max(np.abs(A_vertices - A))) / max(float(np.max(np.abs(A))), 1e-300),
            float(np.max(np.abs(B_vertices - B))) / max(float(np.max(np.abs(B))), 1e-300),
        )
    if not worst <= 1e-9:
        raise CertificateError(
            f"{where}: the uncertainty vertices do not hold the robots of the box: a robot built from its parameters "
            f"differs from the vertices' combination by {worst:.3g} (relative) in A or B"
        )
    return worst
