"""Certified switching quasi-LPV design for the robot: ``design()`` and the ``Design`` file.

``design(params)`` builds the vertex systems (41)-(42) of the error model (13)
over the Section 5 box and the chosen switching partition, solves the LMIs
(44)-(45), and certifies the answer independently (:mod:`omnilpv.lpv.certificate`)
on the vertices and on a dense sampling of the true parameter set
(heading over [0, 2 pi), |omega| <= omega_bar). A design that fails is refused.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError, SolverError
from ..io import read_json, write_json
from ..lpv.certificate import Certificate, FrozenSamples, certify
from ..lpv.lmiregion import LMIRegion
from ..lpv.polytope import Box
from ..lpv.regions import CirclePartition
from ..lpv.robust import (
    LYAPUNOV_CONDITIONS,
    UncertainSwitchingSystem,
    robust_max_scale,
    robust_max_sigma,
    synthesize_robust,
)
from ..lpv.synthesis import DecayRateFamily, SwitchingPolytopicSystem, synthesize
from ..robot.errormodel import (
    UNCERTAIN_COEFFICIENTS,
    ParameterUncertainty,
    error_matrices,
    input_matrix_lpv,
    polytopic_system,
    scheduling_parameters,
    theta_box,
    uncertain_system,
)
from ..robot.params import Coefficients, RobotParams
from ..robot.trajectory import Circle, Trajectory
from ..validate import is_number, number
from .robust_design import (
    certify_lyapunov,
    certify_uncertainty,
    feedforward_samples,
    invariant_promise,
    largest_promise_scale,
    parameter_scale_within,
    promise_text,
    robust_invariant_design,
)
from .schedule import GainSchedule

__all__ = ["Design", "design", "make_partition", "DESIGN_FORMAT", "bryson_weights"]

DESIGN_FORMAT = "omnilpv.design/1"

#: Checkers of the optional sections of a design file, by section name. A module that
#: adds a section (``saturation`` in :mod:`omnilpv.control.saturation`) registers the
#: function that re-checks it from the numbers alone, so that loading a file re-certifies
#: every section without this module importing the ones built on top of it.
SECTION_CERTIFIERS: dict[str, Callable[[Design], dict[str, Any]]] = {}


def register_section_certifier(section: str, certify_section: Callable[[Design], dict[str, Any]]) -> None:
    """Make :meth:`Design.load` re-check the design file section ``section`` with ``certify_section``.

    ``certify_section(design)`` returns the recomputed certificate of the section (stored
    under ``design.extra[section]["certificate"]``) or raises :class:`CertificateError`.
    """
    SECTION_CERTIFIERS[section] = certify_section


#: Acceptable sizes for Bryson's rule (``Q = diag(1/e_max^2)``, ``R = I / u_max^2``):
#: position 0.1 m and heading 0.1 rad; velocities unweighted (``inf``), which keeps Q of
#: rank 3 and the cost LMIs small (13 x 13 instead of 16 x 16: about three times faster,
#: with the same closed loop on the paper's run to within 0.1 mm).
DEFAULT_ERROR_SCALES = (0.1, math.inf, 0.1, math.inf)


def bryson_weights(
    u_max: float, scales: tuple[float, float, float, float] = DEFAULT_ERROR_SCALES
) -> tuple[np.ndarray, np.ndarray]:
    """``Q, R`` for the guaranteed-cost objective from acceptable error and voltage sizes."""
    pos, vel, head, rate = scales
    Q = np.diag(1.0 / np.array([pos, vel, pos, vel, head, rate]) ** 2)
    R = np.eye(4) / u_max**2
    return Q, R


def make_partition(partition: str | int | CirclePartition) -> CirclePartition:
    """``"quadrants"`` (the paper), ``"single"`` (the standard LPV polytope), or a number of sectors."""
    if isinstance(partition, CirclePartition):
        return partition
    if partition == "quadrants":
        return CirclePartition.sectors_of(4)
    if partition == "single":
        return CirclePartition.single()
    if isinstance(partition, str) and partition.startswith("sectors") and partition[7:].isdigit():
        return CirclePartition.sectors_of(int(partition[7:]))
    if isinstance(partition, (int, np.integer)) and not isinstance(partition, (bool, np.bool_)):
        return CirclePartition.sectors_of(int(partition))
    raise ConfigError(
        f"partition must be 'quadrants', 'single', 'sectorsN' or an integer N >= 3 of sectors, got {partition!r}"
    )


def _check_sigma(sigma: float) -> float:
    return number("sigma (decay rate of the LMI region Re z < -sigma)", sigma, minimum=0.0)


@dataclass(frozen=True, eq=False)
class Design:
    """A certified switching LPV error-feedback design.

    Attributes
    ----------
    params : RobotParams
        The robot the design was made for.
    sigma : float
        LMI region ``Re z < -sigma``.
    partition : CirclePartition
        Switching regions of the heading.
    box : Box
        Bounds of ``(th1, th2, th3)``; vertex gains in ``itertools.product`` order.
    X : ndarray (6, 6)
        Common Lyapunov matrix (``V(e) = e^T X^-1 e``).
    gains : ndarray (R, 8, 4, 6)
        Vertex gains ``K_i^(r)``; ``du = K e``, ``u = u^r - du``.
    certificate : Certificate
        Margins of the independent check.
    """

    params: RobotParams
    sigma: float
    partition: CirclePartition
    box: Box
    X: np.ndarray
    gains: np.ndarray
    certificate: Certificate
    objective: str = "guaranteed_cost"
    synthesis_time_s: float = float("nan")
    solver: str = "CLARABEL"
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def coefficients(self) -> Coefficients:
        return self.params.coefficients()

    @property
    def schedule(self) -> GainSchedule:
        return GainSchedule(self.box, self.partition, self.gains)

    @property
    def min_rate_hz(self) -> float:
        """Lowest controller rate this design accepts: ``max |lambda|`` of its frozen closed loops.

        The sampled loop holds each input for ``dt``; with ``dt |lambda| <= 1`` the hold's
        lag stays small against the fastest closed-loop mode. (On the paper's design the
        loop still converges at 80 Hz and breaks down near 50 Hz, ``dt |lambda| = 2.5``.)
        A robust design (``uncertainty=``) takes the larger of this and the rate below which
        its sampled-data proof fails (``extra["uncertainty"]["certificate"]["sampled_data"]``).
        """
        fastest = self.certificate.max_sampled_abs_eig
        rule = float(fastest) if np.isfinite(fastest) else 0.0
        # a robust design carries a proof of its sampled loop (omnilpv.lpv.sampled): below that rate it fails
        proven = next(
            (
                section["certificate"]["sampled_data"].get("proven_min_rate_hz")
                for section in (self.extra.get(name, {}) for name in SECTIONS)  # robust, or robust saturation-aware
                if "sampled_data" in section.get("certificate", {})
            ),
            None,
        )
        return max(rule, float(proven)) if proven is not None else rule

    @property
    def spec(self) -> dict[str, Any]:
        """What the design was made for, besides the robot."""
        spec = {
            "sigma": self.sigma,
            "partition": self.partition.name,
            "n_regions": self.partition.n_regions,
            "objective": self.objective,
            "theta_box": np.column_stack([self.box.lower, self.box.upper]).tolist(),
        }
        if "uncertainty" in self.extra:  # a robust design is for its box, spreads and trajectory too
            info = self.extra["uncertainty"]
            spec["uncertainty"] = {
                k: info[k]
                for k in ("widths", "heading_spread_rad", "omega_spread_rad_s", "trajectory", "duration_s")
                if k in info
            }
        if "saturation" in self.extra:  # a saturation-aware design is for its mode, box, spreads and trajectory
            info = self.extra["saturation"]
            spec["saturation"] = {
                k: info[k]
                for k in (
                    "mode",
                    "error_box",
                    "reserve_V",
                    "heading_spread_rad",
                    "omega_spread_rad_s",
                    "trajectory",
                    "duration_s",
                )
                if k in info
            }
            if "uncertainty" in info:
                spec["saturation"]["uncertainty"] = info["uncertainty"].get("widths")
        if "lyapunov" in self.extra:  # a condition other than the common X (the default) is part of the spec
            spec["lyapunov"] = self.extra["lyapunov"]["condition"]
        return spec

    @property
    def spec_sha256(self) -> str:
        """SHA-256 of the robot parameters and the specification: compare before reusing a design."""
        return hashlib.sha256(
            json.dumps({"params": self.params.to_dict(), "spec": self.spec}, sort_keys=True).encode()
        ).hexdigest()

    @property
    def max_gain(self) -> float:
        """Largest absolute entry of any vertex gain [V per unit of error]."""
        return float(np.max(np.abs(self.gains)))

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of the design (format ``omnilpv.design/1``)."""
        numbers = _numbers(
            self.params, self.sigma, self.box, self.partition, self.X, self.gains, _section_numbers(self.extra)
        )
        return {
            "format": DESIGN_FORMAT,
            **numbers,
            "partition": {
                "name": self.partition.name,
                "n_regions": self.partition.n_regions,
                "offset": self.partition.offset,
            },
            "objective": self.objective,
            "solver": self.solver,
            "synthesis_time_s": self.synthesis_time_s,
            "certificate": self.certificate.to_dict(),
            "convention": "du = K e, u = sat(u^r - du); e = q_r - q; q = (x, vx, y, vy, theta, omega); "
            "K of a region in itertools.product order over (th1, th2, th3) in {lo, hi}^3",
            "spec": self.spec,
            "spec_sha256": self.spec_sha256,
            "min_rate_hz": self.min_rate_hz,
            **{
                f"{name}_certificate": self.extra[name]["certificate"]
                for name in SECTIONS
                if name in self.extra and "certificate" in self.extra[name]
            },
            "sha256": _digest(numbers),
        }

    def save(self, path: str | Path) -> Path:
        """Write the design as JSON, atomically."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> Design:
        """Read a design file and certify it again; a file whose numbers were edited is refused.

        Raises
        ------
        DesignFileError
            Missing, truncated, not JSON, of another format, or malformed.
        CertificateError
            The numbers do not match their checksum, or fail the certificate.
        """
        path = Path(path)
        # capped, regular files or pipes only, nesting and parser limits as one DesignFileError
        doc = read_json(path, "design file", error=DesignFileError)
        return cls.from_dict(doc, source=f"design file {str(path)!r}")

    @classmethod
    def from_dict(cls, doc: Any, *, source: str = "design") -> Design:
        if not isinstance(doc, dict):
            raise DesignFileError(f"{source}: expected a JSON object, got {type(doc).__name__}")
        fmt = doc.get("format")
        if fmt != DESIGN_FORMAT:
            raise DesignFileError(f"{source}: format {fmt!r} is not supported; expected {DESIGN_FORMAT!r}")
        try:
            params = RobotParams.from_mapping(doc["params"], source=f"{source}: params")
            sigma = _check_sigma(doc["sigma"])
            part = doc["partition"]
            if part["name"] == "single":
                partition = CirclePartition.single()
            else:
                partition = CirclePartition.sectors_of(int(part["n_regions"]), offset=float(part["offset"]))
            lo_hi = np.array(doc["theta_box"], dtype=float)
            box = Box(lo_hi[:, 0], lo_hi[:, 1])
            X = np.array(doc["X"], dtype=float)
            gains = np.array([r["K"] for r in doc["regions"]], dtype=float)
            objective = str(doc.get("objective", "unknown"))
            solver = str(doc.get("solver", "unknown"))
            synthesis_time = float(doc.get("synthesis_time_s") or float("nan"))
            digest = doc["sha256"]
            sections = {name: doc[name] for name in SECTIONS if doc.get(name) is not None}
            for name, section in sections.items():
                if not isinstance(section, dict):
                    raise TypeError(f"{name} must be an object")
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            if isinstance(exc, (ConfigError,)):
                raise DesignFileError(f"{source}: {exc}") from None
            raise DesignFileError(f"{source}: malformed or missing field ({type(exc).__name__}: {exc})") from None
        expected_shape = (partition.n_regions, box.n_vertices, 4, 6)
        if X.shape != (6, 6) or gains.shape != expected_shape or box.dim != 3:
            raise DesignFileError(
                f"{source}: X must be 6x6 and K must have shape {expected_shape}, got {X.shape} and {gains.shape}"
            )
        extra: dict[str, Any] = {name: dict(section) for name, section in sections.items()}
        if _digest(_numbers(params, sigma, box, partition, X, gains, _section_numbers(extra))) != digest:
            raise CertificateError(
                f"{source}: the numbers do not match the checksum written with them (the file was edited); "
                "redesign with `omnilpv design` instead of editing gains by hand"
            )
        cert = certify_design(params, sigma, partition, box, X, gains)
        loaded = cls(params, sigma, partition, box, X, gains, cert, objective, synthesis_time, solver, extra)
        for name in sections:
            certify_section = SECTION_CERTIFIERS.get(name)
            if certify_section is None:  # never trust a stored certificate: no checker, no design
                raise DesignFileError(
                    f"{source}: has a {name!r} section but no checker for it is registered "
                    "(import omnilpv.control, which registers it)"
                )
            try:
                extra[name]["certificate"] = certify_section(loaded)
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                if isinstance(exc, ConfigError):
                    raise DesignFileError(f"{source}: {name} section: {exc}") from None
                raise DesignFileError(f"{source}: malformed {name} section ({type(exc).__name__}: {exc})") from None
        return loaded


#: Optional sections of a design file, each re-checked on load by its registered certifier.
SECTIONS = ("saturation", "uncertainty", "virtual_actuators", "lyapunov")


def _section_numbers(extra: dict[str, Any]) -> dict[str, Any]:
    """The optional sections of a design, without their (recomputed) certificates."""
    return {name: {k: v for k, v in extra[name].items() if k != "certificate"} for name in SECTIONS if name in extra}


def _numbers(
    params: RobotParams,
    sigma: float,
    box: Box,
    partition: CirclePartition,
    X: np.ndarray,
    gains: np.ndarray,
    sections: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The fields that define a design's behaviour, as plain JSON values."""
    return {
        **(sections or {}),
        "params": params.to_dict(),
        "sigma": sigma,
        "X": X.tolist(),
        "theta_box": np.column_stack([box.lower, box.upper]).tolist(),
        "regions": [
            {"theta_interval": [s.start, s.stop], "vertices": s.polygon.vertices.tolist(), "K": K.tolist()}
            for s, K in zip(partition.sectors, gains, strict=False)
        ],
    }


def _digest(numbers: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(numbers, sort_keys=True).encode()).hexdigest()


def frozen_samples(
    co: Coefficients,
    box: Box,
    partition: CirclePartition,
    *,
    n_theta: int = 720,
    n_omega: int = 25,
    omega_max: float | None = None,
) -> FrozenSamples:
    """Dense sampling of the true parameter set: heading over [0, 2 pi), |omega| <= omega_max."""
    w = co.omega_bar if omega_max is None else omega_max
    theta, omega = np.meshgrid(
        np.linspace(0.0, 2.0 * np.pi, n_theta, endpoint=False), np.linspace(-w, w, n_omega), indexing="ij"
    )
    q = np.zeros(theta.shape + (6,))
    q[..., 4], q[..., 5] = theta, omega
    th = scheduling_parameters(q.reshape(-1, 6), co)
    A, B = error_matrices(th, co)
    region = partition.regions_of(theta.ravel())
    return FrozenSamples(region=region, gamma=box.coordinates(th[:, :3]), A=A, B=B)


def certify_design(
    params: RobotParams, sigma: float, partition: CirclePartition, box: Box, X: np.ndarray, gains: np.ndarray
) -> Certificate:
    """The independent check of item 7: vertex LMIs, X > 0, and the dense frozen sampling."""
    co = params.coefficients()
    # The vertex LMIs cover only the box: it must hold every (th1, th2, th3) the robot reaches
    # with |omega| up to the bound the box states (a file whose box was edited smaller on one side
    # would otherwise pass on the frozen samples alone, with clipped gains the LMIs never saw).
    omega = _box_omega(co, box)
    reach = theta_box(co, omega_max=max(omega, 0.0))
    tol = 2e-9 * (1.0 + np.abs(reach.upper))
    if omega < 0 or np.any(box.lower > reach.lower + tol) or np.any(box.upper < reach.upper - tol):
        raise CertificateError(
            f"design refused: its theta box {np.column_stack([box.lower, box.upper]).tolist()} does not contain "
            f"the scheduling parameters (th1, th2, th3) of this robot for |omega| <= {omega:.6g} rad/s, "
            f"{np.column_stack([reach.lower, reach.upper]).tolist()}; the vertex LMIs would not cover them. Redesign."
        )
    system = polytopic_system(co, box, partition)
    samples = frozen_samples(co, box, partition, omega_max=omega)
    return certify(system, LMIRegion.halfplane(sigma), X, list(gains), samples=samples)


def _box_omega(co: Coefficients, box: Box) -> float:
    """The angular-speed bound a box was built for (inverse of :func:`theta_box`)."""
    return float(box.upper[1] - abs(co.A11 - co.A22) / 2.0)


def design(
    params: RobotParams | None = None,
    *,
    sigma: float = 0.1,
    partition: str | int | CirclePartition = "quadrants",
    objective: str = "guaranteed_cost",
    omega_max: float | None = None,
    error_scales: tuple[float, float, float, float] = DEFAULT_ERROR_SCALES,
    max_gain: float | None = None,
    margin: float = 1e-6,
    formulation: str = "clarabel",
    solver: str = "CLARABEL",
    uncertainty: Mapping[str, float] | None = None,
    lyapunov: str = "common",
    trajectory: Trajectory | None = None,
    heading_spread: float = 0.5,
    omega_spread: float = 1.0,
    duration: float | None = None,
) -> Design:
    """Design and certify the switching quasi-LPV tracking controller of Section 4.

    Parameters
    ----------
    params
        Robot parameters; Table 1 (:meth:`RobotParams.paper`) when omitted.
    sigma
        Pole region ``Re z < -sigma`` of (45); the paper uses 0.1.
    partition
        ``"quadrants"`` (the paper's four regions, switching at ``theta = k pi/2``),
        an integer ``N >= 3`` of equal sectors, or ``"single"`` (one polytope around
        the circle, which contains the origin and is infeasible).
    objective
        ``"guaranteed_cost"`` (default; Bryson weights from ``error_scales`` and
        ``u_max``), ``"min_gain"`` or ``"feasibility"``: see :mod:`omnilpv.lpv.synthesis`.
    omega_max
        Angular-speed bound of the ``th2, th3`` box; ``omega_bar`` of Section 5 by default.
    error_scales
        Acceptable (position [m], velocity [m/s], heading [rad], angular rate [rad/s]);
        ``inf`` leaves that error out of the cost.
    max_gain
        Bound on the spectral norm of every vertex gain [V per unit error]; needs
        ``objective="min_gain"`` or ``"feasibility"``. When ``sigma`` cannot be met
        within it, the error names the largest ``sigma`` that can.
    margin, formulation, solver
        Passed to :func:`omnilpv.lpv.synthesize`.
    uncertainty
        Relative half-widths of Table 1 parameters (``{"M": 0.1, "J": 0.15, "Bv": 0.3}``) and/or
        of the lumped coefficients ``A11 ... K33``: the design then holds for every robot of the
        box (:mod:`omnilpv.control.robust_design`), and ``design.extra["uncertainty"]`` states what it
        promises (sets ``E``, ``F`` and the time ``T``) for ``trajectory``. The cost is the
        nominal robot's; the decay rate ``sigma`` holds for every robot.
    lyapunov
        ``"common"`` (one quadratic Lyapunov matrix for every robot; the only one with the
        promise of ``uncertainty``) or, for the nominal design, ``"dilated"`` (the same common ``X``
        with a slack ``G`` and ``K = L G^-1``, Apkarian-Tuan-Bernussou; objective ``"min_gain"`` or
        ``"feasibility"``; its gain bound ``max_gain`` is less conservative, so it reaches a larger
        ``sigma`` within one; stored with ``G`` in the design file and re-checked on load).
        ``"parameter"`` and ``"switched"`` are refused with the reason (:mod:`omnilpv.lpv.robust`:
        the promise needs a common ``X``; the heading switching has no dwell time).
    trajectory, duration, heading_spread, omega_spread
        With ``uncertainty``: the path whose nominal feedforward sets the voltage headroom and
        the mismatch (the paper's circle by default), the stretch of it the promise covers [s]
        (the path's own duration or period by default, else 20 s), and how far the robot's
        heading [rad] and angular speed [rad/s] may stray from the path's inside ``E``.

    Raises
    ------
    InfeasibleDesignError
        With the reason when the LMIs have no solution.
    CertificateError
        When the solver's answer fails the independent check.
    """
    params = RobotParams.paper() if params is None else params
    if not isinstance(params, RobotParams):
        raise ConfigError(f"params must be a RobotParams, got {type(params).__name__}")
    sigma = _check_sigma(sigma)
    make_partition(partition)  # validates
    if omega_max is not None:
        number("omega_max", omega_max, minimum=0.0, unit="rad/s")
    items = list(error_scales) if isinstance(error_scales, (list, tuple, np.ndarray)) else []
    # numbers only (a string such as 'a' is not a scale; inf is: that error is not weighted)
    scales = tuple(float(v) if is_number(v) and not math.isnan(v) else math.nan for v in items)
    if len(scales) != 4 or not all(v > 0 for v in scales) or all(math.isinf(v) for v in scales):
        raise ConfigError(
            f"error_scales must be 4 numbers > 0 (m, m/s, rad, rad/s; inf: not weighted), "
            f"at least one finite, got {error_scales!r}"
        )
    if max_gain is not None:
        number("max_gain", max_gain, minimum=0.0, exclusive=True, unit="(V per unit error)")
        if objective == "guaranteed_cost":
            raise ConfigError(
                "max_gain needs objective='min_gain' or 'feasibility' (they normalise X >= I, "
                "which turns K X K^T <= g^2 I into ||K|| <= g)"
            )
    _check_lyapunov(lyapunov, uncertainty=uncertainty, objective=objective, formulation=formulation, solver=solver)
    if uncertainty is not None:
        if formulation != "clarabel" or solver != "CLARABEL":
            raise ConfigError(
                "design(uncertainty=...) builds its LMIs for Clarabel directly: leave formulation "
                "and solver at their defaults"
            )
        options = dict(
            sigma=sigma,
            partition=partition,
            objective=objective,
            omega_max=omega_max,
            error_scales=scales,
            max_gain=max_gain,
            margin=margin,
            uncertainty=uncertainty or {},
            lyapunov=lyapunov,
            trajectory=trajectory,
            heading_spread=heading_spread,
            omega_spread=omega_spread,
            duration=duration,
        )
        try:  # a design is immutable: equal specifications share one (as _design_cached does)
            part = make_partition(partition)
            key = json.dumps(
                [
                    params.to_dict(),
                    part.name,
                    part.offset,
                    sorted(dict(uncertainty or {}).items()),
                    None if trajectory is None else trajectory.to_dict(),
                    {k: v for k, v in options.items() if k not in ("partition", "uncertainty", "trajectory")},
                ],
                sort_keys=True,
                default=str,
            )
        except (TypeError, ValueError, NotImplementedError, AttributeError):
            key = None
        if key is not None and key in _ROBUST_CACHE:
            return _ROBUST_CACHE[key]
        found = _robust_design(params, **options)  # type: ignore[arg-type]
        if key is not None:
            if len(_ROBUST_CACHE) >= 8:
                _ROBUST_CACHE.pop(next(iter(_ROBUST_CACHE)))
            _ROBUST_CACHE[key] = found
        return found
    return _design_cached(
        params, sigma, partition, objective, omega_max, scales, max_gain, margin, formulation, solver, lyapunov
    )


def _check_lyapunov(lyapunov: Any, *, uncertainty: Any, objective: str, formulation: str, solver: str) -> None:
    """Refuse, by name, a Lyapunov condition that is not sound for this design (derivations in
    :mod:`omnilpv.lpv.robust`)."""
    if lyapunov not in LYAPUNOV_CONDITIONS:
        raise ConfigError(f"lyapunov must be one of {', '.join(map(repr, LYAPUNOV_CONDITIONS))}, got {lyapunov!r}")
    if lyapunov == "switched":
        raise ConfigError(
            "lyapunov='switched' is not sound for the robot: its regions switch on the heading, which can cross one "
            "boundary back and forth arbitrarily fast, so no dwell time holds and a jump-free switching needs X_r = "
            "X_s, i.e. the common X; and the quadrants are relabellings of one another, so per-region matrices "
            "certify no more than the common one. Use lyapunov='common' (or 'dilated' without uncertainty); "
            "omnilpv.lpv.synthesize_robust offers 'switched' for switching signals with a dwell time"
        )
    if uncertainty is not None and lyapunov != "common":
        raise ConfigError(
            f"design(uncertainty=...) makes its promise (sets E, F, time T for every robot of the box) with one "
            f"common Lyapunov matrix, so lyapunov must be 'common' there, got {lyapunov!r}; 'dilated' works for the "
            "nominal design (no uncertainty), and omnilpv.lpv.synthesize_robust offers 'parameter' for robust "
            "stability and decay rate alone"
        )
    if lyapunov == "parameter":
        raise ConfigError(
            "lyapunov='parameter' depends on the uncertain coefficients, and this design has no "
            "uncertainty: with one plant it is lyapunov='dilated' (common X with a slack G)"
        )
    if lyapunov == "dilated":
        if objective not in ("min_gain", "feasibility"):
            raise ConfigError(
                f"lyapunov='dilated' normalises its Lyapunov matrix (X >= I): objective must be "
                f"'min_gain' or 'feasibility', got {objective!r}"
            )
        if formulation != "clarabel" or solver != "CLARABEL":
            raise ConfigError(
                "lyapunov='dilated' builds its LMIs for Clarabel directly: leave formulation and "
                "solver at their defaults"
            )


_ROBUST_CACHE: dict[str, Design] = {}


def _robust_design(
    params: RobotParams,
    *,
    sigma: float,
    partition: Any,
    objective: str,
    omega_max: float | None,
    error_scales: tuple[float, float, float, float],
    max_gain: float | None,
    margin: float,
    uncertainty: Mapping[str, float],
    lyapunov: str,
    trajectory: Trajectory | None,
    heading_spread: float,
    omega_spread: float,
    duration: float | None,
) -> Design:
    """The robust design of :func:`design` (``uncertainty=``): invariant-set LMIs, certificate and promise."""
    if objective != "guaranteed_cost" or max_gain is not None:
        raise ConfigError(
            "design(uncertainty=...) has its own objective (the smallest attracting set F inside the "
            "largest unsaturated set E): leave objective and max_gain at their defaults"
        )
    box_widths = ParameterUncertainty(params, uncertainty)  # validates names and widths
    if box_widths.is_nominal:
        raise ConfigError(
            "uncertainty has no width > 0: leave it out for the nominal design (there is no mismatch "
            "to bound, and the promise would be the nominal certificate)"
        )
    trajectory = Circle() if trajectory is None else trajectory
    if not isinstance(trajectory, Trajectory):
        raise ConfigError(f"trajectory must be an omnilpv Trajectory, got {type(trajectory).__name__}")
    for name, value in (("heading_spread", heading_spread), ("omega_spread", omega_spread)):
        number(f"{name} (how far the robot may stray from the path inside E)", value, minimum=0.0, exclusive=True)
    part = make_partition(partition)
    co = params.coefficients()
    if duration is None:
        duration = float(getattr(trajectory, "duration", getattr(trajectory, "period", 20.0)))
    duration = number(
        "duration (of the trajectory the promise covers)", duration, minimum=0.0, exclusive=True, maximum=1e5, unit="s"
    )
    samples = feedforward_samples(trajectory, duration=duration)
    path_omega = float(np.max(np.abs(np.asarray(samples["dp"])[2])))
    needed = path_omega + omega_spread  # inside E, |omega| stays below this
    omega_bound = min(box_widths.omega_bar_max(co.u_max), needed) if omega_max is None else omega_max
    if omega_bound < needed:
        raise ConfigError(
            f"omega_max = {omega_bound:g} rad/s is below the path's |omega| plus omega_spread "
            f"({needed:.4g} rad/s), which the robot may reach inside E"
        )
    box = theta_box(co, omega_max=omega_bound)
    system = uncertain_system(co, box, part, box_widths)
    try:
        found = robust_invariant_design(
            system, co, box_widths, samples, sigma=sigma, heading_spread=heading_spread, omega_spread=omega_spread
        )
    except InfeasibleDesignError as exc:
        raise InfeasibleDesignError(_explain_robust(params, box_widths, part, box, sigma, str(exc))) from None
    solution, alpha, gamma = found["solution"], found["alpha"], found["gamma"]
    X, gains = solution.X, np.array(solution.gains)
    cert = certify_design(params, sigma, part, box, X, gains)
    try:
        promise = invariant_promise(
            X, gains, alpha, gamma, headroom=found["headroom"], heading_spread=heading_spread, omega_spread=omega_spread
        )
    except CertificateError as exc:
        raise InfeasibleDesignError(
            f"{exc}. {_largest_promise(params, box_widths, part, box, samples, sigma, heading_spread, omega_spread)}"
        ) from None
    section: dict[str, Any] = {
        "widths": box_widths.to_dict(),
        "lyapunov": lyapunov,
        "seed": 0,
        "coefficient_box": {
            "names": list(UNCERTAIN_COEFFICIENTS),
            "lower": box_widths.lower.tolist(),
            "upper": box_widths.upper.tolist(),
        },
        "n_vertex_lmis": solution.n_vertex_lmis,
        "solve_time_s": found["solve_time_s"],
        "trajectory": trajectory.to_dict(),
        "duration_s": duration,
        "feedforward_samples": samples,
        "heading_spread_rad": heading_spread,
        "omega_spread_rad_s": omega_spread,
        "Q": found["Q"].tolist(),
        "promise": promise,
    }
    section["promise"]["statement"] = promise_text(section)
    d = Design(
        params,
        sigma,
        part,
        box,
        X,
        gains,
        cert,
        "robust_invariant_set",
        found["solve_time_s"],
        "clarabel:CLARABEL",
        {"uncertainty": section},
    )
    section["certificate"] = certify_uncertainty(d)
    return d


def _largest_promise(
    params: RobotParams,
    widths: ParameterUncertainty,
    part: CirclePartition,
    box: Box,
    samples: dict[str, Any],
    sigma: float,
    heading_spread: float,
    omega_spread: float,
) -> str:
    """The largest box that still has a promise: a bisection on the coefficient box shrunk about the nominal
    robot, on one problem built once (:func:`~omnilpv.control.robust_design.largest_promise_scale`), then the
    largest parameter box inside it."""
    co = params.coefficients()
    try:
        scale, gamma = largest_promise_scale(
            uncertain_system(co, box, part, widths),
            co,
            widths,
            samples,
            sigma=sigma,
            heading_spread=heading_spread,
            omega_spread=omega_spread,
        )
    except (InfeasibleDesignError, SolverError):
        return "No box, however small, was found with a promise at alpha = 2: slow the trajectory or widen the spreads"
    t, largest = _parameter_box_within(params, widths, scale)
    return (
        f"The largest box found with a promise is the coefficient box shrunk by {scale:.2f} (attraction level "
        f"{gamma:.3g}; bisection at alpha = 2 on one problem), which holds the parameter box of the widths scaled "
        f"by {t:.2f}: {largest}"
    )


def _parameter_box_within(
    params: RobotParams, widths: ParameterUncertainty, scale: float
) -> tuple[float, dict[str, float]]:
    """The largest scaling of the widths whose box lies in the coefficient box shrunk by ``scale``, and those
    widths rounded down (so that the named box stays inside)."""
    t = parameter_scale_within(params, widths, scale)
    return t, {k: math.floor(t * v * 1e4) / 1e4 for k, v in widths.to_dict().items()}


def _explain_robust(
    params: RobotParams,
    widths: ParameterUncertainty,
    part: CirclePartition,
    box: Box,
    sigma: float,
    solver_message: str,
) -> str:
    """Why the robust LMIs failed, with the largest sigma (or uncertainty) that is feasible; both
    bisections run on a problem built once."""
    co = params.coefficients()
    system = uncertain_system(co, box, part, widths)
    try:
        best, _ = robust_max_sigma(system, upper=max(sigma, 1e-3), tol=1e-3 * max(sigma, 1.0))
        return (
            f"{solver_message}; the robust LMIs for Re z < {-sigma:g} over the box {widths.to_dict()} alone are "
            f"feasible up to sigma = {best:.4g} (bisection, common Lyapunov matrix)"
        )
    except InfeasibleDesignError:
        pass
    try:  # the coefficient box shrunk by s: its vertices are affine in s, so one problem serves every s
        scale, _ = robust_max_scale(system, LMIRegion.halfplane(sigma), tol=0.02, full_box_fails=True)
    except InfeasibleDesignError:
        scale = 0.0
    t, largest = _parameter_box_within(params, widths, scale)
    return (
        f"no design of partition {part.name!r} holds for every robot of the uncertainty box {widths.to_dict()}, "
        f"even for sigma = 0 ({solver_message}); the largest box found feasible for Re z < {-sigma:g} is the "
        f"coefficient box shrunk by {scale:.2f} (bisection on one problem), which holds the parameter box of the "
        f"widths scaled by {t:.2f}: {largest}: narrow the uncertainty"
    )


@functools.lru_cache(maxsize=16)
def _design_cached(
    params: RobotParams,
    sigma: float,
    partition: Any,
    objective: str,
    omega_max: float | None,
    error_scales: tuple[float, float, float, float],
    max_gain: float | None,
    margin: float,
    formulation: str,
    solver: str,
    lyapunov: str = "common",
) -> Design:
    """The solve and certificate behind :func:`design`; a design is immutable, so equal specs share one."""
    part = make_partition(partition)
    co = params.coefficients()
    box = theta_box(co, omega_max=omega_max)
    system = polytopic_system(co, box, part)
    Q, R = bryson_weights(co.u_max, error_scales)
    region = LMIRegion.halfplane(sigma)
    if lyapunov == "dilated":
        return _dilated_design(params, sigma, part, box, system, objective, max_gain, margin)
    try:
        solution = synthesize(
            system,
            region,
            objective=objective,  # type: ignore[arg-type]
            state_weight=Q,
            input_weight=R,
            margin=margin,
            formulation=formulation,
            solver=solver,
            gain_bound=max_gain,
        )
    except (InfeasibleDesignError, SolverError) as exc:
        if max_gain is not None:
            _explain_gain_bound(system, part, sigma, max_gain, margin)
        # An objective can make the solver stumble on an infeasible problem (numerical
        # error instead of a certificate of infeasibility). The bare LMIs (44)-(45)
        # decide: infeasible there means the specification itself cannot be met.
        try:
            synthesize(system, region, objective="feasibility", margin=margin, formulation=formulation, solver=solver)
        except InfeasibleDesignError as bare:
            raise InfeasibleDesignError(_infeasibility_reason(co, part, sigma, str(bare))) from None
        raise SolverError(
            f"{exc}; the bare LMIs (44)-(45) are feasible, so objective {objective!r} "
            "is what failed: try objective='min_gain' or 'feasibility'"
        ) from None
    gains = np.array(solution.gains)
    cert = certify_design(params, sigma, part, box, solution.X, gains)
    return Design(params, sigma, part, box, solution.X, gains, cert, objective, solution.solve_time_s, solution.solver)


def _dilated_design(
    params: RobotParams,
    sigma: float,
    part: CirclePartition,
    box: Box,
    system: SwitchingPolytopicSystem,
    objective: str,
    max_gain: float | None,
    margin: float,
) -> Design:
    """The nominal design with the dilated LMI (common ``X``, slack ``G``, ``K = L G^-1``; Apkarian, Tuan and
    Bernussou 2001): stored with ``G`` and ``eps``, re-checked by the extended LMI and, its ``X`` being a
    common quadratic Lyapunov matrix of the closed loop, by the main certificate."""
    plant = UncertainSwitchingSystem.certain(system)
    try:
        solution = synthesize_robust(
            plant,
            LMIRegion.halfplane(sigma),
            lyapunov="dilated",  # type: ignore[arg-type]
            objective=objective,
            margin=margin,
            gain_bound=max_gain,
        )
    except InfeasibleDesignError as exc:
        if max_gain is None:
            raise InfeasibleDesignError(_infeasibility_reason(params.coefficients(), part, sigma, str(exc))) from None
        try:  # the largest sigma within the gain bound, on a problem built once
            best, _ = robust_max_sigma(
                plant,
                lyapunov="dilated",
                upper=max(sigma, 1e-3),
                tol=1e-3 * max(sigma, 1.0),
                gain_bound=max_gain,
                margin=margin,
                eps=0.01,
            )
        except InfeasibleDesignError:
            raise InfeasibleDesignError(
                f"no dilated design of partition {part.name!r} keeps every vertex gain within "
                f"||K|| <= {max_gain:g}, even for sigma = 0: raise max_gain"
            ) from None
        raise InfeasibleDesignError(
            f"sigma = {sigma:g} cannot be met by the dilated LMIs with vertex gains ||K|| <= "
            f"{max_gain:g}; the largest sigma found within that bound is {best:.4g} "
            "(bisection, eps = 0.01): lower sigma to it, or raise max_gain"
        ) from None
    gains = np.array(solution.gains)
    cert = certify_design(params, sigma, part, box, solution.X, gains)
    found = Design(
        params,
        sigma,
        part,
        box,
        solution.X,
        gains,
        cert,
        objective,
        solution.solve_time_s,
        "clarabel:CLARABEL",
        {"lyapunov": {"condition": "dilated", "G": solution.G.tolist(), "eps": solution.eps}},
    )
    found.extra["lyapunov"]["certificate"] = certify_lyapunov(found)
    return found


def _explain_gain_bound(
    system: SwitchingPolytopicSystem, part: CirclePartition, sigma: float, max_gain: float, margin: float
) -> None:
    """Raise with the largest sigma that the gain bound allows (bisection on the built problem)."""

    try:
        best, _ = DecayRateFamily(system, objective="feasibility", gain_bound=max_gain, margin=margin).max_sigma(
            upper=max(sigma, 1e-3), tol=1e-3 * max(sigma, 1.0)
        )
    except InfeasibleDesignError:
        raise InfeasibleDesignError(
            f"no design of partition {part.name!r} keeps every vertex gain within ||K|| <= {max_gain:g}, "
            "even for sigma = 0: raise max_gain"
        ) from None
    raise InfeasibleDesignError(
        f"sigma = {sigma:g} cannot be met with vertex gains ||K|| <= {max_gain:g}; the largest sigma found "
        f"within that bound is {best:.4g} (bisection): lower sigma to it, or raise max_gain"
    )


def _infeasibility_reason(co: Coefficients, part: CirclePartition, sigma: float, solver_message: str) -> str:
    origin = np.zeros(2)
    holding = [k for k, s in enumerate(part.sectors) if s.polygon.contains(origin)]
    if holding:
        rank = int(np.linalg.matrix_rank(input_matrix_lpv(0.0, 0.0, co)))
        return (
            f"partition {part.name!r} is infeasible: the polytope of (sin theta, cos theta) of region(s) "
            f"{holding} contains the origin, where B(theta) loses rank (rank {rank} of 6x4, eq. (40): only the "
            "heading row remains), so the translation errors are uncontrollable there and no gain can place "
            f"the poles in Re z < {-sigma:g}. Use partition='quadrants' or more sectors. ({solver_message})"
        )
    return (
        f"{solver_message}. The specification Re z < {-sigma:g} cannot be met with partition "
        f"{part.name!r}; try a smaller sigma, more sectors, or a smaller omega_max"
    )


register_section_certifier("uncertainty", certify_uncertainty)
register_section_certifier("lyapunov", certify_lyapunov)
