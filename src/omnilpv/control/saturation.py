"""Saturation-aware designs with a certified region of attraction (the paper's first future work): the voltage
budget that the trajectory's feedforward leaves, a certified set ``E = {e^T X^-1 e <= 1}`` kept within the heading
and angular-speed spreads, and ``mode="avoid"`` (no wheel saturates from ``E``) or ``mode="allow"`` (generalised
sector condition); with ``uncertainty=`` for every robot of a box, re-checked by :func:`certify_saturation` on
design and on load (docs/theory/certificates.md, "The saturation section").
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Mapping
from typing import Any, Literal, cast

import numpy as np

from ..errors import CertificateError, ConfigError
from ..lpv.certificate import check_fields, file_array, verify_claims
from ..lpv.lmiregion import LMIRegion
from ..lpv.synthesis import box_vertices, synthesize_saturated
from ..robot.errormodel import ParameterUncertainty
from ..robot.feasibility import check_trajectory, feedforward_model, feedforward_peaks
from ..robot.params import RobotParams
from ..robot.trajectory import Circle, Trajectory
from ..robot.trajectory_io import trajectory_from_dict
from ..validate import number
from .design import (
    Design,
    certify_design,
    check_sigma,
    make_partition,
    read_gains,
    register_section_certifier,
    scheduling_box,
    vertex_system,
)
from .robust_design import feedforward_samples, mismatch_bound, rebuild_trajectory, robust_system
from .robust_saturation import (
    ALPHA,
    certify_robust_saturation,
    robust_saturated_solution,
    robust_section,
    vertex_level,
)

__all__ = [
    "voltage_budget",
    "saturation_design",
    "certify_saturation",
    "certified_semi_axes",
    "no_saturation_level",
    "DEFAULT_ERROR_BOX",
]

#: Share of the voltage budget and of the spreads that the LMIs may use.
SAFETY = 0.999

#: Box of initial errors whose scaling is maximised: 1 m in x and y, 0.5 rad in heading, at rest.
DEFAULT_ERROR_BOX = (1.0, 0.0, 1.0, 0.0, 0.5, 0.0)


def voltage_budget(
    trajectory: Trajectory,
    params: RobotParams,
    *,
    duration: float,
    heading_spread: float,
    omega_spread: float,
    rate: float = 100.0,
    n_headings: int = 9,
) -> np.ndarray:
    """Headroom ``h_j = u_max - max |u^r_j|`` per wheel, worst case over the run [V].

    The robot's heading ranges over ``theta_d +- heading_spread`` and its angular speed
    over ``omega_d +- omega_spread``; every Coulomb sign combination is tried.
    """
    co = feedforward_model(params)  # the ring's coefficients or any base's BaseModel
    t = np.linspace(0.0, duration, min(4001, max(2, int(math.ceil(duration * rate)) + 1)))
    p, dp, ddp = trajectory.evaluate(t)
    peak, _ = feedforward_peaks(
        t,
        p,
        dp,
        ddp,
        co,
        heading_offsets=np.linspace(-heading_spread, heading_spread, n_headings),
        omega_offsets=(-omega_spread, 0.0, omega_spread),
    )
    return co.u_max - peak


def certified_semi_axes(X: np.ndarray) -> dict[str, Any]:
    """Extent of ``E`` per coordinate and its semi-axes in the position-error plane."""
    ext = np.sqrt(np.diag(X))
    plane = np.sqrt(np.linalg.eigvalsh(X[np.ix_([0, 2], [0, 2])]))
    return {
        "position_plane_semi_axes_m": plane.tolist(),
        "x_m": float(ext[0]),
        "y_m": float(ext[2]),
        "vx_m_s": float(ext[1]),
        "vy_m_s": float(ext[3]),
        "heading_rad": float(ext[4]),
        "omega_rad_s": float(ext[5]),
    }


def no_saturation_level(X: np.ndarray, gains: np.ndarray, headroom: np.ndarray) -> float:
    """Largest ``c`` with ``|K_i,j e| <= h_j`` for all ``e^T X^-1 e <= c`` (analysis of any design)."""
    use = np.einsum("rijn,nk,rijk->rij", gains, X, gains)  # K_ij X K_ij^T
    return float(np.min(headroom[None, None, :] ** 2 / use))


@functools.lru_cache(maxsize=32)
def _budget_of(
    trajectory: str, params: RobotParams, duration: float, heading_spread: float, omega_spread: float
) -> np.ndarray:
    """:func:`voltage_budget` of a trajectory given by its JSON description (a pure function of these
    numbers: the same design loaded again does not pay for it twice)."""
    budget = voltage_budget(
        trajectory_from_dict(json.loads(trajectory)),
        params,
        duration=duration,
        heading_spread=heading_spread,
        omega_spread=omega_spread,
    )
    budget.setflags(write=False)
    return budget


def stored_headroom(design: Design) -> tuple[np.ndarray, Trajectory]:
    """The headroom recomputed from the design file's trajectory and spreads, minus its reserve [V].

    Raises
    ------
    CertificateError
        When the stored ``headroom_V`` is not what the trajectory leaves on some wheel.
    """
    info = design.extra["saturation"]
    trajectory = rebuild_trajectory("saturation-aware design refused", info["trajectory"])
    duration = number("saturation.duration_s", info["duration_s"], minimum=0.0, exclusive=True, maximum=1e6)
    reserve = number("saturation.reserve_V", info["reserve_V"], minimum=0.0)
    spreads = (
        number("saturation.heading_spread_rad", info["heading_spread_rad"], minimum=0.0, exclusive=True),
        number("saturation.omega_spread_rad_s", info["omega_spread_rad_s"], minimum=0.0, exclusive=True),
    )
    if isinstance(info["trajectory"], dict) and info["trajectory"].get("kind") == "csv":  # the file may change
        budget = voltage_budget(
            trajectory, design.params, duration=duration, heading_spread=spreads[0], omega_spread=spreads[1]
        )
    else:
        budget = _budget_of(
            json.dumps(trajectory.to_dict(), sort_keys=True, default=str), design.params, duration, *spreads
        )
    fresh = budget - reserve
    n_wheels = design.params.n_wheels
    stored = file_array("saturation.headroom_V", info["headroom_V"], shape=(n_wheels,), unit="V")
    # the file's headroom must be the trajectory's: more would be a budget the feedforward does not
    # leave, less a claim about the file that is not true of it
    if stored.shape != (n_wheels,) or not np.all(np.abs(stored - fresh) <= 1e-9 * design.params.u_max):
        raise CertificateError(
            f"saturation-aware design refused: its stored headroom {np.round(stored, 6).tolist()} V is not what its "
            f"trajectory leaves (recomputed {np.round(fresh, 6).tolist()} V after the {reserve:g} V reserve): "
            "the file was edited; redesign instead"
        )
    return fresh, trajectory


#: Fields of a design file's ``saturation`` section: the inputs (mode, reserve, error box, spreads,
#: trajectory, duration, ``G`` and ``S`` of ``allow``, the robust subsection), and the claims recomputed on
#: load and compared (``headroom_V`` from the trajectory, ``box_scale`` and ``certified_set`` from ``X``).
SATURATION_FIELDS = frozenset(
    {
        "mode",
        "headroom_V",
        "reserve_V",
        "error_box",
        "box_scale",
        "heading_spread_rad",
        "omega_spread_rad_s",
        "certified_set",
        "trajectory",
        "duration_s",
        "G",
        "S",
        "uncertainty",
        "certificate",
    }
)


def box_scale_of(X: np.ndarray, error_box: np.ndarray) -> float:
    """The largest ``rho`` with ``rho * error_box`` inside ``E = {e^T X^-1 e <= 1}`` (its corners inside)."""
    corners = box_vertices(error_box)
    return float(1.0 / np.sqrt(np.max(np.einsum("vi,ij,vj->v", corners, np.linalg.inv(X), corners))))


def _read_section(design: Design) -> dict[str, Any]:
    """The ``saturation`` section with its fields and ranges checked (before any numerical work)."""
    info = check_fields(
        "saturation",
        design.extra["saturation"],
        SATURATION_FIELDS,
        required=(
            "mode",
            "headroom_V",
            "reserve_V",
            "error_box",
            "heading_spread_rad",
            "omega_spread_rad_s",
            "trajectory",
            "duration_s",
        ),
    )
    mode = info["mode"]
    if mode not in ("avoid", "allow"):
        raise ConfigError(f"saturation.mode must be 'avoid' or 'allow', got {mode!r}")
    if mode == "allow" and not ("G" in info and "S" in info):
        raise ConfigError("saturation: mode 'allow' needs its dead-zone gains G and multipliers S")
    if mode == "avoid" and ("G" in info or "S" in info):
        raise ConfigError("saturation: mode 'avoid' has no G or S (they belong to mode 'allow')")
    box = file_array("saturation.error_box", info["error_box"], shape=(6,), minimum=0.0, unit="(m, m/s, rad, rad/s)")
    if not np.any(box > 0):
        raise ConfigError("saturation.error_box must have a width > 0")
    if mode == "allow":
        read_gains("saturation.G", info["G"], shape=design.gains.shape, u_max=design.params.u_max)
        n_wheels = design.params.n_wheels
        shape = (design.partition.n_regions, n_wheels) if "uncertainty" in info else (n_wheels,)
        file_array("saturation.S", info["S"], shape=shape, unit="(sector multipliers)")
    number("saturation.reserve_V", info["reserve_V"], minimum=0.0, maximum=0.9 * design.params.u_max, unit="V")
    return info


def certify_saturation(design: Design) -> dict[str, Any]:
    """Check the saturation part of a design independently; raise :class:`CertificateError` if it fails.

    The headroom is recomputed from the stored trajectory (:func:`stored_headroom`). ``avoid``:
    ``K_ij X K_ij^T <= h_j^2`` at every vertex gain. ``allow``: the sector LMIs at every vertex
    pair and the validity of ``G`` on ``E``. Both: ``E`` within the spreads. With an uncertainty
    box: :func:`~omnilpv.control.robust_saturation.certify_robust_saturation` instead, over
    scheduling x uncertainty. The section's ``box_scale`` and ``certified_set`` are recomputed from
    ``X`` and must be the stored ones; the section then holds the recomputed values.
    """
    info = _read_section(design)
    X = design.X
    h, trajectory = stored_headroom(design)
    if "uncertainty" in info:
        margins = certify_robust_saturation(
            design,
            headroom=h,
            trajectory=trajectory,
            duration=float(info["duration_s"]),
            heading_spread=float(info["heading_spread_rad"]),
            omega_spread=float(info["omega_spread_rad_s"]),
        )
        margins = {"headroom_V": h.tolist(), **margins}
    else:
        margins = _certify_nominal_saturation(design, info, h)
    # what E holds, recomputed from X (the solver's box scale is a lower bound of it, to its precision)
    claims = {
        "box_scale": box_scale_of(X, np.asarray(info["error_box"], dtype=float)),
        "certified_set": certified_semi_axes(X),
    }
    for name, fresh in claims.items():
        if name in info:
            verify_claims(f"saturation.{name}", info[name], fresh)
        info[name] = fresh
    return margins


def _certify_nominal_saturation(design: Design, info: dict[str, Any], h: np.ndarray) -> dict[str, Any]:
    X = design.X
    ext = np.sqrt(np.diag(X))
    worst_extent = max(ext[4] / info["heading_spread_rad"], ext[5] / info["omega_spread_rad_s"])
    if info["mode"] == "avoid":
        limited = design.gains
    else:
        limited = design.gains - np.asarray(info["G"])
    use = float(np.max(np.einsum("rijn,nk,rijk->rij", limited, X, limited) / h[None, None, :] ** 2))
    margins: dict[str, Any] = {"max_input_use": use, "max_extent_ratio": float(worst_extent), "headroom_V": h.tolist()}
    if info["mode"] == "allow":
        S = np.diag(info["S"])
        system = vertex_system(design.params, design.box, design.partition)
        worst = -np.inf
        region = LMIRegion.halfplane(design.sigma)
        for reg, K, G in zip(system.regions, design.gains, np.asarray(info["G"]), strict=False):
            for A_i, K_i, G_i in zip(reg.A, K, G, strict=False):
                W_i = G_i @ X
                for B_w in reg.B:
                    M = (A_i + B_w @ K_i) @ X
                    block = np.block([[region.block(X, M), B_w @ S - W_i.T], [S @ B_w.T - W_i, -2.0 * S]])
                    worst = max(worst, float(np.max(np.linalg.eigvalsh(block))))
        margins["max_eig_sector_lmi"] = worst
        if worst >= 0 or np.min(np.diag(S)) <= 0:
            raise CertificateError(
                f"saturated design refused: a sector LMI has eigenvalue {worst:.3g} (must be < 0) or a "
                f"multiplier S is not positive (smallest {np.min(np.diag(S)):.3g})"
            )
    if use >= 1.0 or worst_extent >= 1.0:
        raise CertificateError(
            f"saturation-aware design refused: the feedback uses {use:.4g} of its voltage budget on E "
            f"(must be < 1) and E reaches {worst_extent:.4g} of its allowed spread (must be < 1)"
        )
    return margins


register_section_certifier("saturation", certify_saturation)


def saturation_design(
    params: RobotParams | None = None,
    trajectory: Trajectory | None = None,
    *,
    mode: str = "avoid",
    sigma: float = 0.1,
    partition: Any = "symmetric",
    error_box: tuple[float, ...] = DEFAULT_ERROR_BOX,
    duration: float | None = None,
    heading_spread: float = 1.0,
    omega_spread: float = 1.0,
    reserve: float = 0.1,
    margin: float = 1e-5,
    uncertainty: Mapping[str, float] | None = None,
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
        path's inside ``E``: they set the budget and the box of the scheduling variables.
    reserve
        Share of ``u_max`` kept out of the feedback's budget, for the feedforward of a
        reference that joins the path from elsewhere (:mod:`omnilpv.governor`).
    uncertainty
        Relative half-widths of Table 1 parameters or lumped coefficients (as in
        :func:`omnilpv.design`): the set then holds for every robot of that box, with the
        promise ``E``, ``F``, ``T`` in ``extra["saturation"]["uncertainty"]["promise"]``
        (:mod:`omnilpv.control.robust_saturation`). ``error_box`` then only reports how much
        of it ``E`` holds (``box_scale``); the LMIs maximise the attraction instead.

    Raises
    ------
    ConfigError
        When the feedforward leaves no headroom on some wheel (the path is too fast), or for a
        bad uncertainty (an unknown name, a width outside [0, 1), a box where B loses rank).
    InfeasibleDesignError
        When no gains meet the conditions, or (with ``uncertainty``) they make no promise.
    """
    params = RobotParams.paper() if params is None else params
    trajectory = Circle() if trajectory is None else trajectory
    sigma = check_sigma(sigma)
    if mode not in ("avoid", "allow"):
        raise ConfigError(f"saturation mode must be 'avoid' or 'allow' (or 'ignore' for design()), got {mode!r}")
    for name, value in (("heading_spread", heading_spread), ("omega_spread", omega_spread)):
        number(name, value, minimum=0.0, exclusive=True)
    box = np.asarray(error_box, dtype=float)
    if box.shape != (6,) or not np.all(np.isfinite(box)) or np.any(box < 0) or not np.any(box > 0):
        raise ConfigError(
            f"error_box must be 6 numbers >= 0 (x, vx, y, vy, theta, omega), not all 0, got {error_box!r}"
        )
    duration = float(getattr(trajectory, "duration", 20.0) if duration is None else duration)
    part = make_partition(partition, params)
    co = feedforward_model(params)  # u_max and omega_bar: the ring's coefficients or any base's BaseModel
    widths = None
    if uncertainty is not None:
        widths = ParameterUncertainty(params, uncertainty, source="uncertainty")  # names and widths checked
        if widths.is_nominal:
            raise ConfigError("uncertainty has no width > 0: leave it out for the nominal saturation-aware design")
    check = check_trajectory(trajectory, params, duration=duration)
    # the polytope must hold for every robot of the box: the largest omega_bar there bounds |omega|
    # (on a base, the box covers the path's |omega| plus the spread, which E keeps: no such bound is needed)
    if widths is None:
        omega_limit = co.omega_bar
    else:
        omega_limit = math.inf if widths.base else widths.omega_bar_max(co.u_max)
    omega_max = min(omega_limit, check.max_abs_omega + omega_spread)
    if number("reserve (share of u_max)", reserve, minimum=0.0, maximum=0.9) == 0.9:
        raise ConfigError(f"reserve must be a share of u_max in [0, 0.9), got {reserve!r}")
    # inside E the angular speed strays by at most the spread the polytope allows (the stored one,
    # which the certificate recomputes the budget with)
    omega_room = omega_max - check.max_abs_omega
    headroom = (
        voltage_budget(trajectory, params, duration=duration, heading_spread=heading_spread, omega_spread=omega_room)
        - reserve * co.u_max
    )
    if np.any(headroom <= 0.05 * co.u_max):
        j = int(np.argmin(headroom))
        raise ConfigError(
            f"the feedforward leaves {headroom[j]:.3g} V of the {co.u_max:g} V on wheel {j} (worst case over headings "
            f"within {heading_spread:g} rad): too little for any feedback; slow the trajectory down"
        )
    box_theta = scheduling_box(params, omega_max=omega_max)
    extent = np.array([np.inf, np.inf, np.inf, np.inf, heading_spread, omega_room])
    if widths is not None:
        return _robust_saturation_design(
            params,
            trajectory,
            widths,
            mode=mode,
            sigma=sigma,
            part=part,
            box_theta=box_theta,
            box=box,
            duration=duration,
            headroom=headroom,
            heading_spread=heading_spread,
            extent=extent,
            reserve=reserve,
        )
    system = vertex_system(params, box_theta, part)
    start = time.perf_counter()
    # 0.1 % kept back, so the independent check can demand a strict inequality against the real limits
    sol = synthesize_saturated(
        system,
        LMIRegion.halfplane(sigma),
        headroom=SAFETY * headroom,
        box=box,
        mode=cast("Literal['avoid', 'allow']", mode),  # checked above
        max_extent=SAFETY * extent,
        margin=margin,
    )
    elapsed = time.perf_counter() - start
    gains = np.array(sol.gains)
    cert = certify_design(params, sigma, part, box_theta, sol.X, gains)
    extra = _section(
        mode,
        headroom,
        reserve * co.u_max,
        box,
        box_scale_of(sol.X, box),  # what E holds, from X (the solver's scale is a lower bound, to its precision)
        heading_spread,
        float(extent[5]),
        sol.X,
        trajectory,
        duration,
    )
    if mode == "allow":
        assert sol.S is not None  # synthesize_saturated returns S with mode 'allow'
        extra["saturation"]["G"] = np.array(sol.aux_gains).tolist()
        extra["saturation"]["S"] = np.diag(sol.S).tolist()
    d = Design(
        params, sigma, part, box_theta, sol.X, gains, cert, f"saturation_{mode}", elapsed, "clarabel:CLARABEL", extra
    )
    extra["saturation"]["certificate"] = certify_saturation(d)
    return d


def _section(
    mode: str,
    headroom: np.ndarray,
    reserve_V: float,
    box: np.ndarray,
    box_scale: float,
    heading_spread: float,
    omega_spread: float,
    X: np.ndarray,
    trajectory: Trajectory,
    duration: float,
) -> dict[str, Any]:
    """The ``saturation`` section of a design file (without ``G``, ``S`` and the certificate)."""
    return {
        "saturation": {
            "mode": mode,
            "headroom_V": headroom.tolist(),
            "reserve_V": reserve_V,
            "error_box": box.tolist(),
            "box_scale": box_scale,
            "heading_spread_rad": heading_spread,
            "omega_spread_rad_s": omega_spread,
            "certified_set": certified_semi_axes(X),
            "trajectory": trajectory.to_dict(),
            "duration_s": duration,
        }
    }


def _robust_saturation_design(
    params: RobotParams,
    trajectory: Trajectory,
    widths: ParameterUncertainty,
    *,
    mode: str,
    sigma: float,
    part: Any,
    box_theta: Any,
    box: np.ndarray,
    duration: float,
    headroom: np.ndarray,
    heading_spread: float,
    extent: np.ndarray,
    reserve: float,
) -> Design:
    """:func:`saturation_design` over an uncertainty box (see :mod:`omnilpv.control.robust_saturation`)."""
    co = feedforward_model(params)
    alpha = max(ALPHA, 2.0 * sigma)
    omega_spread = float(extent[5])
    samples = feedforward_samples(trajectory, duration=duration)
    Q = mismatch_bound(samples, co, widths, heading_spread=heading_spread, omega_spread=omega_spread)
    system = robust_system(params, box_theta, part, widths)
    start = time.perf_counter()
    found = robust_saturated_solution(system, mode=mode, alpha=alpha, headroom=headroom, Q=Q, extent=extent)
    elapsed = time.perf_counter() - start
    X, gains = found["X"], found["gains"]
    gamma = found["gamma"]
    if widths.base:  # the level the checker derives, not the solver's (a tiny one differs in its 6th digit)
        aux, S = (found["G"], np.asarray(found["S"])) if mode == "allow" else (None, None)
        gamma = vertex_level(system, X, gains, alpha, Q, aux=aux, S=S)
    section = robust_section(
        found,
        uncertainty=widths,
        mode=mode,
        alpha=alpha,
        gamma=gamma,
        Q=Q,
        headroom=headroom,
        heading_spread=heading_spread,
        omega_spread=omega_spread,
    )
    cert = certify_design(params, sigma, part, box_theta, X, gains)
    # the share of the error box inside E (reported; the LMIs maximise the attraction, not this)
    box_scale = box_scale_of(X, box)
    extra = _section(
        mode, headroom, reserve * co.u_max, box, box_scale, heading_spread, omega_spread, X, trajectory, duration
    )
    extra["saturation"]["uncertainty"] = section
    if mode == "allow":
        extra["saturation"]["G"] = found["G"].tolist()
        extra["saturation"]["S"] = np.asarray(found["S"]).tolist()
    d = Design(
        params, sigma, part, box_theta, X, gains, cert, f"robust_saturation_{mode}", elapsed, "clarabel:CLARABEL", extra
    )
    extra["saturation"]["certificate"] = certify_saturation(d)
    return d
