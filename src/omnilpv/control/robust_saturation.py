"""Robust saturation-aware designs: the certified set holds for every robot of a parameter box, with ``avoid``
(:func:`omnilpv.lpv.robust.synthesize_invariant_set`) or ``allow`` (the sector condition of
:mod:`omnilpv.lpv.robust_saturated`) at every vertex of scheduling x uncertainty, the robust design's promise
(``E``, ``F``, ``T``), and :func:`certify_robust_saturation` to re-check it from the numbers and the trajectory
alone (docs/theory/certificates.md, "Robust and saturation-aware together").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import CertificateError, InfeasibleDesignError
from ..lpv.certificate import certify, check_fields, file_array, verify_claims
from ..lpv.lmiregion import LMIRegion
from ..lpv.robust import UncertainSwitchingSystem, synthesize_invariant_set, vertex_closed_loops
from ..lpv.robust_saturated import sector_attraction_level, sector_blocks, synthesize_robust_saturated
from ..lpv.sampled import sampled_data_certificate
from ..robot.base_uncertainty import factors_between
from ..robot.errormodel import ParameterUncertainty, coefficient_vector
from ..robot.feasibility import feedforward_model
from ..robot.params import RobotParams
from ..robot.trajectory import Trajectory
from ..validate import count, number
from .robust_design import (
    N_ROBOTS,
    STATE_SCALE,
    attraction_level,
    box_spin_of,
    check_stored_promise,
    check_vertex_cover,
    checked_mismatch_use,
    coefficient_box,
    feedforward_samples,
    frozen_box_samples,
    invariant_promise,
    promise_statement,
    robust_system,
    section_uncertainty,
    verify_promise,
)

__all__ = [
    "ALPHA",
    "STATE_SCALE",
    "robust_saturated_solution",
    "certify_robust_saturation",
    "CertifiedPromise",
    "promise_of",
    "promise_levels",
    "promise_violations",
    "vertex_level",
]

#: Decay rate of ``V`` towards its attraction level (the robust design's default; at least ``2 sigma``).
ALPHA = 2.0
#: Share of the headroom and spreads the LMIs may use: the independent check demands strict inequalities.
SAFETY = 0.999
#: Controller rate at which the sampled-data certificate is stored (the paper's).
CERTIFIED_RATE_HZ = 1000.0


def robust_saturated_solution(
    system: UncertainSwitchingSystem,
    *,
    mode: str,
    alpha: float,
    headroom: np.ndarray,
    Q: np.ndarray,
    extent: np.ndarray,
) -> dict[str, Any]:
    """Solve the robust ``avoid`` or ``allow`` LMIs; ``X``, ``gains``, ``G`` and ``S`` (``allow``) and ``gamma``.

    One headroom for every wheel (the smallest): the quarter-turn relabelling of the wheels then
    maps region onto region, and one quadrant is solved instead of four.
    """
    h = np.full(system.n_inputs, SAFETY * float(np.min(headroom)))
    if mode == "avoid":
        solution, gamma = synthesize_invariant_set(
            system, alpha=alpha, headroom=h, disturbance_bound=Q, max_extent=SAFETY * extent, state_scale=STATE_SCALE
        )
        return {
            "X": solution.X,
            "gains": np.array(solution.gains),
            "gamma": gamma,
            "solve_time_s": solution.solve_time_s,
            "n_vertex_lmis": solution.n_vertex_lmis,
        }
    found = synthesize_robust_saturated(
        system, alpha=alpha, headroom=h, disturbance_bound=Q, max_extent=SAFETY * extent, state_scale=STATE_SCALE
    )
    return {
        "X": found.X,
        "gains": np.array(found.gains),
        "G": np.array(found.aux_gains),
        "S": found.S,
        "gamma": found.gamma,
        "solve_time_s": found.solve_time_s,
        "n_vertex_lmis": found.n_vertex_lmis,
    }


def _vertex_data(
    system: UncertainSwitchingSystem, gains: np.ndarray, aux: np.ndarray | None, S: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray]:
    """Every vertex ``(r, i, w, u)`` as stacks: closed loops, inputs ``T_u B_w``, ``G_i``, ``S_r`` and the
    open loops ``A_i + dA_u`` (for the sampled-data proof)."""
    closed, inputs, dead, mult, open_loop = [], [], [], [], []
    for r, (reg, K) in enumerate(zip(system.regions, gains, strict=False)):
        cl = vertex_closed_loops(reg, K)  # (N, W, U, n, n)
        N, W, U = cl.shape[:3]
        TB = np.einsum("unp,wpm->wunm", reg.T, reg.B)
        closed.append(cl.reshape(-1, *cl.shape[3:]))
        inputs.append(np.broadcast_to(TB[None], (N, *TB.shape)).reshape(-1, *TB.shape[2:]))
        open_loop.append(np.broadcast_to(reg.open_loops(), cl.shape).reshape(-1, *cl.shape[3:]))
        if aux is not None and S is not None:
            dead.append(np.repeat(np.asarray(aux[r]), W * U, axis=0))
            mult.append(np.tile(np.asarray(S[r]), (N * W * U, 1)))
    stack = np.concatenate
    return (
        stack(closed),
        stack(inputs),
        stack(dead) if dead else None,
        stack(mult) if mult else None,
        stack(open_loop),
    )


def _level(
    closed: np.ndarray,
    inputs: np.ndarray,
    dead: np.ndarray | None,
    mult: np.ndarray | None,
    X: np.ndarray,
    alpha: float,
    Q: np.ndarray,
) -> float:
    """The attraction level of the stack: the plain S-procedure (``avoid``) or with the sector terms (``allow``)."""
    if dead is None or mult is None:
        return attraction_level(closed, X, alpha, Q)
    return sector_attraction_level(sector_blocks(closed, inputs, X, dead @ X, mult, alpha), Q, alpha)


def vertex_level(
    system: UncertainSwitchingSystem,
    X: np.ndarray,
    gains: np.ndarray,
    alpha: float,
    Q: np.ndarray,
    *,
    aux: np.ndarray | None = None,
    S: np.ndarray | None = None,
) -> float:
    """The attraction level the checker derives at every vertex of ``system`` (with the sector terms of the dead-zone
    gains ``aux`` and multipliers ``S`` for ``allow``): a base's promise is written with it."""
    closed, inputs, dead, mult, _ = _vertex_data(system, gains, aux, S)
    return _level(closed, inputs, dead, mult, X, alpha, Q)


#: Fields of the ``saturation.uncertainty`` subsection: the inputs (``widths``, ``alpha``, ``seed``, ``Q``),
#: the claims recomputed on load and compared (``promise`` but its ``alpha``, ``coefficient_box``), and
#: ``n_vertex_lmis``, written by older versions (the solver's count, not a claim: dropped on load).
ROBUST_FIELDS = frozenset({"widths", "alpha", "seed", "Q", "coefficient_box", "promise", "n_vertex_lmis"})


def certify_robust_saturation(
    design: Any,
    *,
    headroom: np.ndarray,
    trajectory: Trajectory,
    duration: float,
    heading_spread: float,
    omega_spread: float,
) -> dict[str, Any]:
    """Check the robust part of a saturation-aware design from its numbers; raise :class:`CertificateError`.

    ``headroom`` is the one recomputed from ``trajectory`` (never the stored one). Checks, in NumPy:

    1. the polytope covers ``|omega| <= max |omega_d| + omega_spread`` (which holds inside ``E``);
    2. ``Q`` bounds the mismatch on the trajectory's samples (``w^T Q^-1 w <= 1``);
    3. every vertex of scheduling x uncertainty: the largest ``nu`` of the S-procedure
       (with the sector terms for ``allow``), and from it ``gamma``;
    4. 2,000 sampled robots (corners, then uniform), 16 frozen (heading, omega) points each:
       frozen eigenvalues in ``Re z < -alpha/2`` and an attraction level no above the vertices';
    5. ``E`` within the headroom (``K``, or ``K - G`` for ``allow``) and the spreads; ``F``, ``T`` follow.
    """
    info = design.extra["saturation"]
    robust = check_fields(
        "saturation.uncertainty",
        info["uncertainty"],
        ROBUST_FIELDS,
        required=("widths", "alpha", "Q", "promise"),
    )
    co = feedforward_model(design.params)
    uncertainty = section_uncertainty("saturation.uncertainty.widths", design.params, robust["widths"])
    seed = count("saturation.uncertainty.seed", robust.get("seed", 0), minimum=0, maximum=2**32 - 1)
    alpha = number("saturation.uncertainty.alpha", robust["alpha"], minimum=0.0, exclusive=True)
    if alpha < 2.0 * design.sigma * (1 - 1e-12):
        raise CertificateError(
            f"robust saturation-aware design refused: alpha = {alpha:g} is below 2 sigma = "
            f"{2 * design.sigma:g}, so V's decay does not give the claimed pole region"
        )
    Q = file_array("saturation.uncertainty.Q", robust["Q"], shape=(6, 6), unit="(m/s^2)^2, (rad/s^2)^2")
    stored_promise = robust["promise"]
    allow = info["mode"] == "allow"
    aux = np.asarray(info["G"], dtype=float) if allow else None
    S = np.asarray(info["S"], dtype=float) if allow else None
    if (
        aux is not None
        and S is not None
        and (
            aux.shape != design.gains.shape
            or S.shape != (design.partition.n_regions, design.params.n_wheels)
            or not np.all(S > 0)
        )
    ):
        raise CertificateError(
            f"robust saturated design refused: G must have the gains' shape {design.gains.shape} "
            f"and S one positive diagonal per region, got {aux.shape} and {S.shape}"
        )
    widths = uncertainty.to_dict()
    if "coefficient_box" in robust:
        verify_claims("saturation.uncertainty.coefficient_box", robust["coefficient_box"], coefficient_box(uncertainty))
    check_stored_promise(
        "saturation.uncertainty.promise",
        stored_promise,
        design.X,
        design.gains - aux if allow else design.gains,
        widths,
        heading_spread=heading_spread,
        omega_spread=omega_spread,
        saturating=allow,
        base=uncertainty.base,
    )
    samples = feedforward_samples(trajectory, duration=duration)
    omega_box = box_spin_of(design.params, design.box, samples, omega_spread, where="robust saturation-aware design")
    w_use = checked_mismatch_use("saturation.uncertainty.Q", samples, co, uncertainty, Q, heading_spread, omega_spread)
    system = robust_system(design.params, design.box, design.partition, uncertainty)
    check_vertex_cover(
        design.params,
        uncertainty,
        system,
        design.box,
        omega_max=omega_box,
        seed=seed,
        where="robust saturation-aware design refused",
    )
    closed, inputs, dead, mult, open_loop = _vertex_data(system, design.gains, aux, S)
    gamma = _level(closed, inputs, dead, mult, design.X, alpha, Q)
    if not math.isfinite(gamma):
        raise CertificateError(
            f"robust saturation-aware design refused: at some vertex of scheduling x uncertainty V does not "
            f"decay at the promise's rate alpha = {alpha:g} (its S-procedure block is not negative definite)"
        )
    limited = design.gains - aux if allow else design.gains
    fresh = invariant_promise(
        design.X, limited, alpha, gamma, headroom=headroom, heading_spread=heading_spread, omega_spread=omega_spread
    )  # raises when E saturates, leaves a spread, or F is not in E
    # the stored claims first (a cheap refusal of an edited file), then the 2,000 sampled robots
    robust["promise"] = verify_promise(
        "saturation.uncertainty.promise", stored_promise, fresh, widths, saturating=allow, base=uncertainty.base
    )
    robust["coefficient_box"] = coefficient_box(uncertainty)
    robust.pop("n_vertex_lmis", None)  # written by older versions: how many LMIs the solver had, not a claim
    frozen = frozen_box_samples(
        design.params, uncertainty, design.box, design.partition, omega_max=omega_box, seed=seed
    )
    sampled = certify(
        robust_system(design.params, design.box, design.partition, None).nominal,
        LMIRegion.halfplane(alpha / 2.0),
        design.X,
        list(design.gains),
        samples=frozen,
        raise_on_failure=False,
    )
    schedule = lambda stack: np.einsum("si,simn->smn", frozen.gamma, stack[frozen.region])  # noqa: E731
    K_sched = schedule(np.asarray(design.gains))
    gamma_sampled = _level(
        frozen.A + frozen.B @ K_sched,
        frozen.B,
        schedule(aux) if aux is not None else None,
        S[frozen.region] if S is not None else None,
        design.X,
        alpha,
        Q,
    )
    if not (
        sampled.max_sampled_pole_margin < 0 and sampled.max_sampled_lyapunov < 0 and gamma_sampled <= gamma * (1 + 1e-9)
    ):
        raise CertificateError(
            f"robust saturation-aware design refused: on {N_ROBOTS} sampled robots a frozen closed loop has an "
            f"eigenvalue margin {sampled.max_sampled_pole_margin:.3g} or Lyapunov margin "
            f"{sampled.max_sampled_lyapunov:.3g} (must be < 0), or attraction level {gamma_sampled:.4g} above the "
            f"vertices' {gamma:.4g}"
        )
    # the proof of the sampled loop covers the linear loop (for ``allow``: where no wheel saturates)
    sampled_loop = sampled_data_certificate(open_loop, closed - open_loop, design.X, CERTIFIED_RATE_HZ)
    return {
        "attraction_level": gamma,
        "mismatch_use": w_use,
        "input_use": fresh["input_use"],
        "spread_use": fresh["spread_use"],
        "n_vertices": int(closed.shape[0]),
        "n_robots": N_ROBOTS,
        "n_frozen_samples": sampled.n_samples,
        "max_sampled_real_part": sampled.max_sampled_real_part,
        "sampled_attraction_level": gamma_sampled,
        "sampled_data": sampled_loop.to_dict(),
    }


def robust_section(
    design_parts: Mapping[str, Any],
    *,
    uncertainty: ParameterUncertainty,
    mode: str,
    alpha: float,
    gamma: float,
    Q: np.ndarray,
    headroom: np.ndarray,
    heading_spread: float,
    omega_spread: float,
) -> dict[str, Any]:
    """The ``saturation.uncertainty`` section: widths, ``Q``, ``alpha`` and the promise in numbers and words.

    Raises
    ------
    InfeasibleDesignError
        When the solution makes no promise (``F`` not inside ``E``, or ``E`` saturating or leaving a spread).
    """
    limited = design_parts["gains"] - design_parts["G"] if mode == "allow" else design_parts["gains"]
    try:
        promise = invariant_promise(
            design_parts["X"],
            limited,
            alpha,
            gamma,
            headroom=headroom,
            heading_spread=heading_spread,
            omega_spread=omega_spread,
        )
    except CertificateError as exc:
        raise InfeasibleDesignError(
            f"{exc} (robust saturation-aware design, mode {mode!r}, box {uncertainty.to_dict()})"
        ) from None
    # the inputs and the promise; certify_robust_saturation recomputes the promise and stores that
    return {
        "widths": uncertainty.to_dict(),
        "alpha": alpha,
        "seed": 0,
        "Q": np.asarray(Q).tolist(),
        "coefficient_box": coefficient_box(uncertainty),
        "promise": {
            **promise,
            "statement": promise_statement(
                uncertainty.to_dict(), promise, saturating=mode == "allow", base=uncertainty.base
            ),
        },
    }


@dataclass(frozen=True)
class CertifiedPromise:
    """What a robust design promises, for checking runs against it.

    ``X``: ``V = e^T X^-1 e``; a robot is covered when its coefficients lie in ``lower .. upper``
    (:data:`~omnilpv.robot.errormodel.UNCERTAIN_COEFFICIENTS`, the box the design was proven on)
    with the design's ``u_max``, it follows ``trajectory`` (as ``Trajectory.to_dict()``) for at most
    ``duration_s``, its initial error has ``V <= level_E``, the controller runs at ``min_rate_hz``
    or faster and nothing fails. Then ``V <= level_F`` from ``time_T_s`` on.
    """

    X: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    u_max: float
    level_E: float
    level_F: float
    time_T_s: float
    min_rate_hz: float
    source: str
    trajectory: Mapping[str, Any]
    duration_s: float
    nominal: RobotParams | None = None
    """A base's nominal robot (its box is in :data:`~omnilpv.robot.base_uncertainty.BASE_FACTORS` relative to it);
    ``None`` on the paper's ring, whose box is in its coefficients."""

    def covers_robot(self, params: RobotParams, *, rtol: float = 1e-9) -> bool:
        """Whether the robot ``params`` lies in the proven box (on a base: the same wheels and structure, and the
        factors from the nominal robot inside the factor box)."""
        if self.nominal is not None:
            found = factors_between(self.nominal, params)
            if found is None:
                return False
            c = found
        else:
            c = coefficient_vector(params.coefficients())
        slack = rtol * np.maximum(np.abs(self.lower), np.abs(self.upper))
        return bool(
            np.all(c >= self.lower - slack)
            and np.all(c <= self.upper + slack)
            and math.isclose(params.u_max, self.u_max, rel_tol=1e-12)
        )


def promise_of(design: Any) -> CertifiedPromise | None:
    """The promise of a robust design (``design(uncertainty=...)`` or ``saturation_design(uncertainty=...)``),
    ``None`` for a design without one. The box is rebuilt from the widths (not read from the file)
    and the rate is the certificate's recomputed one."""
    if "uncertainty" in design.extra:
        section, source = design.extra["uncertainty"], "uncertainty"
        path = section
    elif "uncertainty" in design.extra.get("saturation", {}):
        section, source = design.extra["saturation"]["uncertainty"], "saturation"
        path = design.extra["saturation"]
    else:
        return None
    cert = design.extra[source].get("certificate", {})
    proven = cert.get("sampled_data", {}).get("proven_min_rate_hz")
    box = ParameterUncertainty(design.params, section["widths"])
    pr = section["promise"]
    return CertifiedPromise(
        X=np.asarray(design.X),
        lower=box.lower,
        upper=box.upper,
        u_max=design.params.u_max,
        level_E=float(pr["level_E"]),
        level_F=float(pr["level_F"]),
        time_T_s=float(pr["time_T_s"]),
        min_rate_hz=float(proven) if proven is not None else math.inf,
        source=source,
        trajectory=path["trajectory"],
        duration_s=float(path["duration_s"]),
        nominal=design.params if box.base else None,
    )


def promise_levels(promise: CertifiedPromise, errors: np.ndarray) -> np.ndarray:
    """``V = e^T X^-1 e`` of errors ``(..., 6)``."""
    X_inv = np.linalg.inv(promise.X)
    return np.einsum("...i,ij,...j->...", errors, X_inv, errors)


def promise_violations(promise: CertifiedPromise, t: np.ndarray, errors: np.ndarray) -> dict[str, np.ndarray]:
    """Per run (``errors`` ``(N, M, 6)`` at times ``t`` ``(M,)``): ``V`` at the start, the largest ``V`` of the
    run and from ``T`` on, and whether the run broke the promise: ``V > level_E`` at some sample, or
    ``V > level_F`` at some sample from ``T`` on (a run that diverged, non-finite, breaks it too)."""
    V = promise_levels(promise, np.asarray(errors, dtype=float))
    V = np.where(np.isfinite(V), V, np.inf)
    after = np.asarray(t) >= promise.time_T_s
    late = np.max(V[:, after], axis=1) if np.any(after) else np.full(V.shape[0], -np.inf)
    peak = np.max(V, axis=1)
    return {
        "V0": V[:, 0],
        "max_V": peak,
        "max_V_after_T": late,
        "left": (peak > promise.level_E) | (late > promise.level_F),
    }
