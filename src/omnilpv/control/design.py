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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError, SolverError
from ..io import read_json, write_json
from ..lpv.certificate import Certificate, FrozenSamples, certify
from ..lpv.lmiregion import LMIRegion
from ..lpv.polytope import Box
from ..lpv.regions import CirclePartition
from ..lpv.synthesis import DecayRateFamily, SwitchingPolytopicSystem, synthesize
from ..robot.errormodel import error_matrices, input_matrix_lpv, polytopic_system, scheduling_parameters, theta_box
from ..robot.params import Coefficients, RobotParams
from ..validate import number
from .schedule import GainSchedule

__all__ = ["Design", "design", "make_partition", "DESIGN_FORMAT", "bryson_weights"]

DESIGN_FORMAT = "omnilpv.design/1"

#: Checkers of the optional sections of a design file, by section name. A module that
#: adds a section (``saturation`` in :mod:`omnilpv.control.saturation`) registers the
#: function that re-checks it from the numbers alone, so that loading a file re-certifies
#: every section without this module importing the ones built on top of it.
SECTION_CERTIFIERS: dict[str, Callable[["Design"], dict[str, Any]]] = {}


def register_section_certifier(section: str, certify_section: Callable[["Design"], dict[str, Any]]) -> None:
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


def bryson_weights(u_max: float, scales: tuple[float, float, float, float] = DEFAULT_ERROR_SCALES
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
    if isinstance(partition, int) and not isinstance(partition, bool):
        return CirclePartition.sectors_of(partition)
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
        """
        fastest = self.certificate.max_sampled_abs_eig
        return float(fastest) if np.isfinite(fastest) else 0.0

    @property
    def spec(self) -> dict[str, Any]:
        """What the design was made for, besides the robot."""
        return {"sigma": self.sigma, "partition": self.partition.name, "n_regions": self.partition.n_regions,
                "objective": self.objective, "theta_box": np.column_stack([self.box.lower, self.box.upper]).tolist()}

    @property
    def spec_sha256(self) -> str:
        """SHA-256 of the robot parameters and the specification: compare before reusing a design."""
        return hashlib.sha256(json.dumps({"params": self.params.to_dict(), "spec": self.spec},
                                         sort_keys=True).encode()).hexdigest()

    @property
    def max_gain(self) -> float:
        """Largest absolute entry of any vertex gain [V per unit of error]."""
        return float(np.max(np.abs(self.gains)))

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of the design (format ``omnilpv.design/1``)."""
        numbers = _numbers(self.params, self.sigma, self.box, self.partition, self.X, self.gains,
                           _saturation_numbers(self.extra))
        return {
            "format": DESIGN_FORMAT,
            **numbers,
            "partition": {"name": self.partition.name, "n_regions": self.partition.n_regions,
                          "offset": self.partition.offset},
            "objective": self.objective,
            "solver": self.solver,
            "synthesis_time_s": self.synthesis_time_s,
            "certificate": self.certificate.to_dict(),
            "convention": "du = K e, u = sat(u^r - du); e = q_r - q; q = (x, vx, y, vy, theta, omega); "
                          "K of a region in itertools.product order over (th1, th2, th3) in {lo, hi}^3",
            "spec": self.spec,
            "spec_sha256": self.spec_sha256,
            "min_rate_hz": self.min_rate_hz,
            **({"saturation_certificate": self.extra["saturation"]["certificate"]}
               if "saturation" in self.extra and "certificate" in self.extra["saturation"] else {}),
            "sha256": _digest(numbers),
        }

    def save(self, path: str | Path) -> Path:
        """Write the design as JSON, atomically."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> "Design":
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
    def from_dict(cls, doc: Any, *, source: str = "design") -> "Design":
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
            saturation = doc.get("saturation")
            if saturation is not None and not isinstance(saturation, dict):
                raise TypeError("saturation must be an object")
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            if isinstance(exc, (ConfigError,)):
                raise DesignFileError(f"{source}: {exc}") from None
            raise DesignFileError(f"{source}: malformed or missing field ({type(exc).__name__}: {exc})") from None
        expected_shape = (partition.n_regions, box.n_vertices, 4, 6)
        if X.shape != (6, 6) or gains.shape != expected_shape or box.dim != 3:
            raise DesignFileError(
                f"{source}: X must be 6x6 and K must have shape {expected_shape}, got {X.shape} and {gains.shape}"
            )
        extra = {"saturation": dict(saturation)} if saturation is not None else {}
        if _digest(_numbers(params, sigma, box, partition, X, gains, _saturation_numbers(extra))) != digest:
            raise CertificateError(
                f"{source}: the numbers do not match the checksum written with them (the file was edited); "
                "redesign with `omnilpv design` instead of editing gains by hand"
            )
        cert = certify_design(params, sigma, partition, box, X, gains)
        loaded = cls(params, sigma, partition, box, X, gains, cert, objective, synthesis_time, solver, extra)
        if saturation is not None:
            certify_section = SECTION_CERTIFIERS.get("saturation")
            if certify_section is None:  # never trust a stored certificate: no checker, no design
                raise DesignFileError(f"{source}: has a 'saturation' section but no checker for it is registered "
                                      "(import omnilpv.control, which registers it)")
            try:
                extra["saturation"]["certificate"] = certify_section(loaded)
            except (KeyError, TypeError, ValueError) as exc:
                raise DesignFileError(f"{source}: malformed saturation section ({type(exc).__name__}: {exc})") from None
        return loaded


def _saturation_numbers(extra: dict[str, Any]) -> dict[str, Any] | None:
    """The saturation section of a design, without its (recomputed) certificate."""
    if "saturation" not in extra:
        return None
    return {k: v for k, v in extra["saturation"].items() if k != "certificate"}


def _numbers(params: RobotParams, sigma: float, box: Box, partition: CirclePartition,
             X: np.ndarray, gains: np.ndarray, saturation: dict[str, Any] | None = None) -> dict[str, Any]:
    """The fields that define a design's behaviour, as plain JSON values."""
    return {
        **({"saturation": saturation} if saturation is not None else {}),
        "params": params.to_dict(),
        "sigma": sigma,
        "X": X.tolist(),
        "theta_box": np.column_stack([box.lower, box.upper]).tolist(),
        "regions": [
            {"theta_interval": [s.start, s.stop], "vertices": s.polygon.vertices.tolist(), "K": K.tolist()}
            for s, K in zip(partition.sectors, gains)
        ],
    }


def _digest(numbers: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(numbers, sort_keys=True).encode()).hexdigest()


def frozen_samples(co: Coefficients, box: Box, partition: CirclePartition, *,
                   n_theta: int = 720, n_omega: int = 25, omega_max: float | None = None) -> FrozenSamples:
    """Dense sampling of the true parameter set: heading over [0, 2 pi), |omega| <= omega_max."""
    w = co.omega_bar if omega_max is None else omega_max
    theta, omega = np.meshgrid(np.linspace(0.0, 2.0 * np.pi, n_theta, endpoint=False),
                               np.linspace(-w, w, n_omega), indexing="ij")
    q = np.zeros(theta.shape + (6,))
    q[..., 4], q[..., 5] = theta, omega
    th = scheduling_parameters(q.reshape(-1, 6), co)
    A, B = error_matrices(th, co)
    region = partition.regions_of(theta.ravel())
    return FrozenSamples(region=region, gamma=box.coordinates(th[:, :3]), A=A, B=B)


def certify_design(params: RobotParams, sigma: float, partition: CirclePartition, box: Box,
                   X: np.ndarray, gains: np.ndarray) -> Certificate:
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
    scales = tuple(float(v) for v in error_scales)
    if len(scales) != 4 or not all(v > 0 for v in scales) or all(math.isinf(v) for v in scales):
        raise ConfigError(f"error_scales must be 4 numbers > 0 (m, m/s, rad, rad/s; inf: not weighted), "
                          f"at least one finite, got {error_scales!r}")
    if max_gain is not None:
        number("max_gain", max_gain, minimum=0.0, exclusive=True, unit="(V per unit error)")
        if objective == "guaranteed_cost":
            raise ConfigError("max_gain needs objective='min_gain' or 'feasibility' (they normalise X >= I, "
                              "which turns K X K^T <= g^2 I into ||K|| <= g)")
    return _design_cached(params, sigma, partition, objective, omega_max, scales, max_gain, margin, formulation,
                          solver)


@functools.lru_cache(maxsize=16)
def _design_cached(params: RobotParams, sigma: float, partition: Any, objective: str, omega_max: float | None,
                   error_scales: tuple[float, float, float, float], max_gain: float | None, margin: float,
                   formulation: str, solver: str) -> Design:
    """The solve and certificate behind :func:`design`; a design is immutable, so equal specs share one."""
    part = make_partition(partition)
    co = params.coefficients()
    box = theta_box(co, omega_max=omega_max)
    system = polytopic_system(co, box, part)
    Q, R = bryson_weights(co.u_max, error_scales)
    region = LMIRegion.halfplane(sigma)
    try:
        solution = synthesize(system, region, objective=objective,  # type: ignore[arg-type]
                              state_weight=Q, input_weight=R, margin=margin, formulation=formulation,
                              solver=solver, gain_bound=max_gain)
    except (InfeasibleDesignError, SolverError) as exc:
        if max_gain is not None:
            _explain_gain_bound(system, part, sigma, max_gain, margin)
        # An objective can make the solver stumble on an infeasible problem (numerical
        # error instead of a certificate of infeasibility). The bare LMIs (44)-(45)
        # decide: infeasible there means the specification itself cannot be met.
        try:
            synthesize(system, region, objective="feasibility", margin=margin, formulation=formulation,
                       solver=solver)
        except InfeasibleDesignError as bare:
            raise InfeasibleDesignError(_infeasibility_reason(co, part, sigma, str(bare))) from None
        raise SolverError(f"{exc}; the bare LMIs (44)-(45) are feasible, so objective {objective!r} "
                          "is what failed: try objective='min_gain' or 'feasibility'") from None
    gains = np.array(solution.gains)
    cert = certify_design(params, sigma, part, box, solution.X, gains)
    return Design(params, sigma, part, box, solution.X, gains, cert, objective, solution.solve_time_s,
                  solution.solver)


def _explain_gain_bound(system: SwitchingPolytopicSystem, part: CirclePartition, sigma: float, max_gain: float,
                        margin: float) -> None:
    """Raise with the largest sigma that the gain bound allows (bisection on the built problem)."""

    try:
        best, _ = DecayRateFamily(system, objective="feasibility", gain_bound=max_gain, margin=margin).max_sigma(
            upper=max(sigma, 1e-3), tol=1e-3 * max(sigma, 1.0))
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
    return (f"{solver_message}. The specification Re z < {-sigma:g} cannot be met with partition "
            f"{part.name!r}; try a smaller sigma, more sectors, or a smaller omega_max")
