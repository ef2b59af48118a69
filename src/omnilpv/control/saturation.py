"""Saturation-aware designs with a certified region of attraction (the paper's first future work).

The paper's design ignores the ±u_max limits. Here the design knows them:

1. **The voltage budget.** Along a trajectory the feedforward ``u^r`` uses part of
   the saturation; the rest, ``h_j = u_max - max_t |u^r_j|`` per wheel, is what the
   feedback may spend. ``u^r`` depends on the robot's own heading and angular speed
   (it is computed at the robot's state), so the worst case is taken over every
   heading within ``heading_spread`` of the path's, every angular speed within
   ``omega_spread`` of the path's, and every Coulomb sign.
2. **The certified set** ``E = {e : e^T X^-1 e <= 1}`` is kept within those spreads
   (``X_55 <= heading_spread^2``, ``X_66 <= omega_spread^2``), so inside ``E`` the
   budget holds, and the scheduling parameters stay in the polytope built for
   ``|omega| <= max|omega_d| + omega_spread``.
3. ``mode="avoid"``: no wheel saturates from anywhere in ``E``; ``mode="allow"``:
   saturation may occur inside ``E`` (generalised sector condition). See
   :func:`omnilpv.lpv.synthesis.synthesize_saturated`.

Inside ``E`` the error converges at the LMI region's rate; ``E`` is as large as possible
in the direction of a box of initial errors given in metres, radians and m/s.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..errors import CertificateError, ConfigError
from ..lpv.lmiregion import LMIRegion
from ..lpv.synthesis import synthesize_saturated
from ..robot.errormodel import polytopic_system, theta_box
from ..robot.feasibility import check_trajectory, feedforward_peaks
from ..robot.params import RobotParams
from ..robot.trajectory import Circle, Trajectory
from ..validate import number
from .design import Design, _check_sigma, certify_design, make_partition, register_section_certifier

__all__ = ["voltage_budget", "saturation_design", "certify_saturation", "certified_semi_axes",
           "no_saturation_level", "DEFAULT_ERROR_BOX"]

#: Share of the voltage budget and of the spreads that the LMIs may use.
SAFETY = 0.999

#: Box of initial errors whose scaling is maximised: 1 m in x and y, 0.5 rad in heading, at rest.
DEFAULT_ERROR_BOX = (1.0, 0.0, 1.0, 0.0, 0.5, 0.0)


def voltage_budget(trajectory: Trajectory, params: RobotParams, *, duration: float, heading_spread: float,
                   omega_spread: float, rate: float = 100.0, n_headings: int = 9) -> np.ndarray:
    """Headroom ``h_j = u_max - max |u^r_j|`` per wheel, worst case over the run [V].

    The robot's heading ranges over ``theta_d +- heading_spread`` and its angular speed
    over ``omega_d +- omega_spread``; every Coulomb sign combination is tried.
    """
    co = params.coefficients()
    t = np.linspace(0.0, duration, min(4001, max(2, int(math.ceil(duration * rate)) + 1)))
    p, dp, ddp = trajectory.evaluate(t)
    peak, _ = feedforward_peaks(t, p, dp, ddp, co,
                                heading_offsets=np.linspace(-heading_spread, heading_spread, n_headings),
                                omega_offsets=(-omega_spread, 0.0, omega_spread))
    return co.u_max - peak


def certified_semi_axes(X: np.ndarray) -> dict[str, Any]:
    """Extent of ``E`` per coordinate and its semi-axes in the position-error plane."""
    ext = np.sqrt(np.diag(X))
    plane = np.sqrt(np.linalg.eigvalsh(X[np.ix_([0, 2], [0, 2])]))
    return {"position_plane_semi_axes_m": plane.tolist(), "x_m": float(ext[0]), "y_m": float(ext[2]),
            "vx_m_s": float(ext[1]), "vy_m_s": float(ext[3]), "heading_rad": float(ext[4]),
            "omega_rad_s": float(ext[5])}


def no_saturation_level(X: np.ndarray, gains: np.ndarray, headroom: np.ndarray) -> float:
    """Largest ``c`` with ``|K_i,j e| <= h_j`` for all ``e^T X^-1 e <= c`` (analysis of any design)."""
    use = np.einsum("rijn,nk,rijk->rij", gains, X, gains)  # K_ij X K_ij^T
    return float(np.min(headroom[None, None, :] ** 2 / use))


def certify_saturation(design: Design) -> dict[str, Any]:
    """Check the saturation part of a design independently; raise :class:`CertificateError` if it fails.

    ``avoid``: ``K_ij X K_ij^T <= h_j^2`` at every vertex gain. ``allow``: the sector LMIs at
    every vertex pair and the validity of ``G`` on ``E``. Both: ``E`` within the spreads.
    """
    info = design.extra["saturation"]
    X = design.X
    h = np.asarray(info["headroom_V"])
    ext = np.sqrt(np.diag(X))
    worst_extent = max(ext[4] / info["heading_spread_rad"], ext[5] / info["omega_spread_rad_s"])
    if info["mode"] == "avoid":
        limited = design.gains
    else:
        limited = design.gains - np.asarray(info["G"])
    use = float(np.max(np.einsum("rijn,nk,rijk->rij", limited, X, limited) / h[None, None, :] ** 2))
    margins: dict[str, Any] = {"max_input_use": use, "max_extent_ratio": float(worst_extent)}
    if info["mode"] == "allow":
        S = np.diag(info["S"])
        co = design.coefficients
        system = polytopic_system(co, design.box, design.partition)
        worst = -np.inf
        region = LMIRegion.halfplane(design.sigma)
        for reg, K, G in zip(system.regions, design.gains, np.asarray(info["G"])):
            for A_i, K_i, G_i in zip(reg.A, K, G):
                W_i = G_i @ X
                for B_w in reg.B:
                    M = (A_i + B_w @ K_i) @ X
                    block = np.block([[region.block(X, M), B_w @ S - W_i.T], [S @ B_w.T - W_i, -2.0 * S]])
                    worst = max(worst, float(np.max(np.linalg.eigvalsh(block))))
        margins["max_eig_sector_lmi"] = worst
        if worst >= 0 or np.min(np.diag(S)) <= 0:
            raise CertificateError(f"saturated design refused: a sector LMI has eigenvalue {worst:.3g} >= 0")
    if use >= 1.0 or worst_extent >= 1.0:
        raise CertificateError(
            f"saturation-aware design refused: the feedback uses {use:.4g} of its voltage budget on E "
            f"(must be <= 1) and E reaches {worst_extent:.4g} of its allowed spread (must be <= 1)"
        )
    return margins


register_section_certifier("saturation", certify_saturation)


def saturation_design(
    params: RobotParams | None = None,
    trajectory: Trajectory | None = None,
    *,
    mode: str = "avoid",
    sigma: float = 0.1,
    partition: Any = "quadrants",
    error_box: tuple[float, ...] = DEFAULT_ERROR_BOX,
    duration: float | None = None,
    heading_spread: float = 1.0,
    omega_spread: float = 1.0,
    reserve: float = 0.1,
    margin: float = 1e-5,
) -> Design:
    """A certified design that knows the saturation (``mode="avoid"`` or ``"allow"``).

    Parameters
    ----------
    trajectory, duration
        The path whose feedforward sets the voltage budget (the paper's circle, 20 s, by default).
    error_box
        Initial errors ``(x, vx, y, vy, theta, omega)`` [m, m/s, rad, rad/s] whose scaling
        inside ``E`` is maximised (``design.extra["saturation"]["box_scale"]``).
    heading_spread, omega_spread
        How far the robot's heading [rad] and angular speed [rad/s] may stray from the
        path's inside ``E``: they set the budget and the ``th2, th3`` box.
    reserve
        Share of ``u_max`` kept out of the feedback's budget, for the feedforward of a
        reference that joins the path from elsewhere (:mod:`omnilpv.governor`).

    Raises
    ------
    ConfigError
        When the feedforward leaves no headroom on some wheel (the path is too fast).
    """
    params = RobotParams.paper() if params is None else params
    trajectory = Circle() if trajectory is None else trajectory
    sigma = _check_sigma(sigma)
    if mode not in ("avoid", "allow"):
        raise ConfigError(f"saturation mode must be 'avoid' or 'allow' (or 'ignore' for design()), got {mode!r}")
    for name, value in (("heading_spread", heading_spread), ("omega_spread", omega_spread)):
        number(name, value, minimum=0.0, exclusive=True)
    box = np.asarray(error_box, dtype=float)
    if box.shape != (6,) or not np.all(np.isfinite(box)) or np.any(box < 0) or not np.any(box > 0):
        raise ConfigError(f"error_box must be 6 numbers >= 0 (x, vx, y, vy, theta, omega), not all 0, got {error_box!r}")
    duration = float(getattr(trajectory, "duration", 20.0) if duration is None else duration)
    part = make_partition(partition)
    co = params.coefficients()
    check = check_trajectory(trajectory, params, duration=duration)
    omega_max = min(co.omega_bar, check.max_abs_omega + omega_spread)
    if number("reserve (share of u_max)", reserve, minimum=0.0, maximum=0.9) == 0.9:
        raise ConfigError(f"reserve must be a share of u_max in [0, 0.9), got {reserve!r}")
    headroom = voltage_budget(trajectory, params, duration=duration, heading_spread=heading_spread,
                              omega_spread=omega_spread) - reserve * co.u_max
    if np.any(headroom <= 0.05 * co.u_max):
        j = int(np.argmin(headroom))
        raise ConfigError(
            f"the feedforward leaves {headroom[j]:.3g} V of the {co.u_max:g} V on wheel {j} (worst case over headings "
            f"within {heading_spread:g} rad): too little for any feedback; slow the trajectory down"
        )
    box_theta = theta_box(co, omega_max=omega_max)
    system = polytopic_system(co, box_theta, part)
    extent = np.array([np.inf, np.inf, np.inf, np.inf, heading_spread, omega_max - check.max_abs_omega])
    start = time.perf_counter()
    # 0.1 % kept back, so the independent check can demand a strict inequality against the real limits
    sol = synthesize_saturated(system, LMIRegion.halfplane(sigma), headroom=SAFETY * headroom, box=box, mode=mode,
                               max_extent=SAFETY * extent, margin=margin)
    elapsed = time.perf_counter() - start
    gains = np.array(sol.gains)
    cert = certify_design(params, sigma, part, box_theta, sol.X, gains)
    extra: dict[str, Any] = {"saturation": {
        "mode": mode, "headroom_V": headroom.tolist(), "reserve_V": reserve * co.u_max, "error_box": box.tolist(),
        "box_scale": sol.box_scale,
        "heading_spread_rad": heading_spread, "omega_spread_rad_s": float(extent[5]),
        "certified_set": certified_semi_axes(sol.X), "trajectory": trajectory.to_dict(), "duration_s": duration,
    }}
    if mode == "allow":
        extra["saturation"]["G"] = np.array(sol.aux_gains).tolist()
        extra["saturation"]["S"] = np.diag(sol.S).tolist()
    d = Design(params, sigma, part, box_theta, sol.X, gains, cert, f"saturation_{mode}", elapsed, "clarabel:CLARABEL",
               extra)
    extra["saturation"]["certificate"] = certify_saturation(d)
    return d
