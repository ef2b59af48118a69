"""Certified switching quasi-LPV design for the robot: ``design()`` and the ``Design`` file.
``design(params)`` builds the vertex systems (41)-(42) of the error model (13)
over the Section 5 box and the chosen switching partition, solves the LMIs
(44)-(45), and certifies the answer independently (:mod:`omnilpv.lpv.certificate`)
on the vertices and on a dense sampling of the true parameter set
(heading over [0, 2 pi), |omega| <= omega_bar). A design that fails is refused.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from ..errors import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError, SolverError
from ..io import read_json, write_json
from ..lpv.certificate import (
    Certificate,
    FrozenSamples,
    certify,
    check_fields,
    check_file_numbers,
    file_array,
    verify_claims,
)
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
    ParameterUncertainty,
    box_omega,
    error_matrices,
    input_matrix_lpv,
    lpv_box,
    lpv_box_omega,
    lpv_coordinates,
    lpv_matrices,
    lpv_scheduling,
    lpv_system,
    polytopic_system,
    scheduling_parameters,
    theta_box,
)
from ..robot.feasibility import feedforward_model
from ..robot.model import BaseModel, base_model
from ..robot.params import Coefficients, RobotParams
from ..robot.trajectory import Circle, Trajectory
from ..validate import count, is_number, number
from .robust_design import (
    certify_lyapunov,
    certify_uncertainty,
    coefficient_box,
    feedforward_samples,
    invariant_promise,
    largest_promise_scale,
    parameter_scale_within,
    promise_statement,
    robust_invariant_design,
    robust_system,
    vertex_attraction_level,
)
from .schedule import GainSchedule

__all__ = [
    "Design",
    "design",
    "make_partition",
    "DESIGN_FORMAT",
    "bryson_weights",
    "GAIN_RESOLUTION",
    "gain_limit",
    "read_gains",
    "lyapunov_matrix",
    "check_sigma",
    "box_omega",
    "certify_design",
    "frozen_samples",
    "scheduling_box",
    "vertex_system",
    "box_spin",
    "frozen_at",
    "sample_states",
    "register_section_certifier",
    "UNCHECKED",
]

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
    u_max: float, scales: tuple[float, float, float, float] = DEFAULT_ERROR_SCALES, *, n_inputs: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """``Q, R`` for the guaranteed-cost objective from acceptable error and voltage sizes (``n_inputs`` wheels)."""
    pos, vel, head, rate = scales
    Q = np.diag(1.0 / np.array([pos, vel, pos, vel, head, rate]) ** 2)
    R = np.eye(n_inputs) / u_max**2
    return Q, R


def is_paper_model(params: RobotParams) -> bool:
    """The paper's ring with the paper's structure: the base whose lumped coefficients A11 ... K33, compiled
    kernels and C export describe it. Any other base is designed and certified on its
    :class:`~omnilpv.robot.model.BaseModel` (docs/theory/wheel-layouts.md)."""
    return params.is_paper_ring and params.structure == "paper"


def box_axes(params: RobotParams) -> int:
    """Number of scheduling variables of a robot's box: 3 on the paper's ring, :func:`lpv_coordinates` else."""
    return 3 if is_paper_model(params) else len(lpv_coordinates(base_model(params)))


def scheduling_box(params: RobotParams, *, omega_max: float | None = None) -> Box:
    """The box of a robot's scheduling variables for ``|omega| <= omega_max``: :func:`theta_box` of the paper's
    ring, :func:`~omnilpv.robot.errormodel.lpv_box` of any other base (its axes, :func:`lpv_coordinates`)."""
    if is_paper_model(params):
        return theta_box(params.coefficients(), omega_max=omega_max)
    return lpv_box(base_model(params), omega_max=omega_max)


def vertex_system(params: RobotParams, box: Box, partition: CirclePartition) -> SwitchingPolytopicSystem:
    """The vertex systems of a robot's error model over ``box`` and ``partition``: (41)-(42) of the paper's ring,
    the quasi-LPV model of any other base, with one input per wheel (docs/theory/wheel-layouts.md)."""
    if is_paper_model(params):
        return polytopic_system(params.coefficients(), box, partition)
    return lpv_system(base_model(params), box, partition)


def symmetric_sectors(params: RobotParams) -> int:
    """The number of heading sectors that follows a base's symmetry: the paper's four on its ring, else the
    smallest multiple of the base's rotation order (:meth:`~omnilpv.robot.model.BaseModel.rotation_order`) that
    is at least four, so the sectors a turn of the base maps onto each other are relabellings solved once (three
    wheels at 120 deg: six sectors of 60 deg, one solved; a six-wheel ring: six, one solved)."""
    if is_paper_model(params):
        return 4
    k = base_model(params).rotation_order()
    return k * math.ceil(4 / k)


def make_partition(partition: str | int | CirclePartition, params: RobotParams | None = None) -> CirclePartition:
    """``"symmetric"`` (sectors that follow the base's symmetry, :func:`symmetric_sectors`: the paper's quadrants
    on its ring), ``"quadrants"`` (the paper), ``"single"`` (the standard LPV polytope), or a number of sectors."""
    if isinstance(partition, CirclePartition):
        return partition
    if partition == "symmetric":
        return CirclePartition.sectors_of(4 if params is None else symmetric_sectors(params))
    if partition == "quadrants":
        return CirclePartition.sectors_of(4)
    if partition == "single":
        return CirclePartition.single()
    if isinstance(partition, str) and partition.startswith("sectors") and partition[7:].isdigit():
        return CirclePartition.sectors_of(int(partition[7:]))
    if isinstance(partition, (int, np.integer)) and not isinstance(partition, (bool, np.bool_)):
        return CirclePartition.sectors_of(int(partition))
    raise ConfigError(
        f"partition must be 'symmetric', 'quadrants', 'single', 'sectorsN' or an integer N >= 3 of sectors, "
        f"got {partition!r}"
    )


def check_sigma(sigma: float) -> float:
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
    def model(self) -> BaseModel:
        """The lumped model of the robot's base (:func:`omnilpv.robot.model.base_model`), for any wheel layout."""
        return base_model(self.params)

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
        """The JSON document of the design (format ``omnilpv.design/1``): a copy, so that editing it leaves the
        design as it was."""
        numbers = _numbers(
            self.params, self.sigma, self.box, self.partition, self.X, self.gains, _section_numbers(self.extra)
        )
        doc = {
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
            "convention": CONVENTION,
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
        return copy.deepcopy(doc)  # the sections' lists are the design's own

    def save(self, path: str | Path) -> Path:
        """Write the design as JSON, atomically."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> Design:
        """Read a design file and certify it again; a file whose numbers were edited is refused.

        Nothing the file states is taken from it: the certificates are recomputed, and every other
        claim (each section's promise, sets and scales, the spec) is recomputed from the stored inputs
        (robot, box, partition, ``X``, gains, each section's inputs) and must agree with what is stored
        (:data:`~omnilpv.lpv.certificate.CLAIM_RTOL`); the loaded design holds the recomputed values.
        Every message names the file and the section.

        Raises
        ------
        DesignFileError
            Missing, truncated, not JSON, of another format, malformed, with an unknown field, or with
            a number out of its range (named with the range, before any numerical work).
        CertificateError
            The numbers do not match their checksum, fail the certificate, or a stored claim is not
            what they give.
        """
        path = Path(path)
        # capped, regular files or pipes only, nesting and parser limits as one DesignFileError
        doc = read_json(path, "design file", error=DesignFileError)
        return cls.from_dict(doc, source=f"design file {str(path)!r}")

    @classmethod
    def from_dict(cls, doc: Any, *, source: str = "design") -> Design:
        """The design of a design file's JSON document, certified again (see :meth:`load`)."""
        try:
            return cls._from_dict(doc, source)
        except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError) as exc:
            # the ranges below keep the checks' arithmetic finite; a file that still breaks it is refused
            raise CertificateError(
                f"{source}: its numbers could not be checked ({type(exc).__name__}: {exc}): refused; "
                "redesign with `omnilpv design`"
            ) from None

    @classmethod
    def _from_dict(cls, doc: Any, source: str) -> Design:
        if not isinstance(doc, dict):
            raise DesignFileError(f"{source}: expected a JSON object, got {type(doc).__name__}")
        fmt = doc.get("format")
        if fmt != DESIGN_FORMAT:
            raise DesignFileError(f"{source}: format {fmt!r} is not supported; expected {DESIGN_FORMAT!r}")
        try:
            check_fields("the file", doc, FILE_FIELDS, required=("params", "sigma", "partition", "theta_box", "X"))
            check_file_numbers(doc)  # finite, within MAGNITUDE_BOUND, not nested deeper than the format
            params = RobotParams.from_mapping(doc["params"], source="params")
            sigma = number("sigma (decay rate of the LMI region Re z < -sigma)", doc["sigma"], minimum=0.0)
            partition = _read_partition(doc["partition"])
            axes = box_axes(params)
            lo_hi = file_array("theta_box", doc["theta_box"], shape=(axes, 2), unit="(scheduling variable bounds)")
            if np.any(lo_hi[:, 0] > lo_hi[:, 1]):
                raise DesignFileError(f"theta_box: each row must be [lower, upper] with lower <= upper, got {lo_hi}")
            box = Box(lo_hi[:, 0], lo_hi[:, 1])
            X = lyapunov_matrix("X", doc["X"])
            gains = _read_gains(doc.get("regions"), partition, params.u_max, vertices=2**axes, n_wheels=params.n_wheels)
            objective, solver, synthesis_time = _read_provenance(doc)
            digest = doc["sha256"]
            sections = {name: doc[name] for name in SECTIONS if doc.get(name) is not None}
            for name, section in sections.items():
                if not isinstance(section, dict):
                    raise DesignFileError(f"{name} must be a table, got {type(section).__name__}")
            _check_objective(objective, sections)
        except CertificateError as exc:  # a stated claim about the partition that is not its own
            raise CertificateError(f"{source}: {exc}") from None
        except (DesignFileError, ConfigError) as exc:
            raise DesignFileError(f"{source}: {exc}") from None
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise DesignFileError(f"{source}: malformed or missing field ({type(exc).__name__}: {exc})") from None
        extra: dict[str, Any] = {name: dict(section) for name, section in sections.items()}
        if _digest(_numbers(params, sigma, box, partition, X, gains, _section_numbers(extra))) != digest:
            raise CertificateError(
                f"{source}: the numbers do not match the checksum written with them (the file was edited); "
                "redesign with `omnilpv design` instead of editing gains by hand"
            )
        # what to_dict wrote for readers and follows from the inputs alone: checked before any numerical work
        unchecked = cls(params, sigma, partition, box, X, gains, UNCHECKED, objective, synthesis_time, solver, extra)
        try:
            _verify_stored_spec(doc, unchecked)
            cert = certify_design(params, sigma, partition, box, X, gains)
        except CertificateError as exc:
            raise CertificateError(f"{source}: {exc}") from None
        loaded = dataclasses.replace(unchecked, certificate=cert)
        for name in sections:
            certify_section = SECTION_CERTIFIERS.get(name)
            if certify_section is None:  # never trust a stored certificate: no checker, no design
                raise DesignFileError(
                    f"{source}: has a {name!r} section but no checker for it is registered "
                    "(import omnilpv.control, which registers it)"
                )
            where = f"{source}: {name} section"
            try:
                # the certifier also replaces the section's claims by their recomputation (after comparing)
                extra[name]["certificate"] = certify_section(loaded)
            except CertificateError as exc:
                raise CertificateError(f"{where}: {exc}") from None
            except (DesignFileError, ConfigError) as exc:
                raise DesignFileError(f"{where}: {exc}") from None
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                raise DesignFileError(f"{where}: malformed ({type(exc).__name__}: {exc})") from None
        try:
            _verify_stored_summary(doc, loaded)
        except CertificateError as exc:
            raise CertificateError(f"{source}: {exc}") from None
        return loaded


#: The certificate of a design not yet checked (read from a file): it passes nothing.
UNCHECKED = Certificate(0.0, math.nan, math.nan, 0, 0, math.nan, math.nan, math.nan)

#: Optional sections of a design file, each re-checked on load by its registered certifier.
SECTIONS = ("saturation", "uncertainty", "virtual_actuators", "lyapunov")


#: Top-level fields of a design file: the inputs read back, the provenance, and what :meth:`Design.to_dict`
#: writes for readers of the JSON (certificates, spec, rate), which :meth:`Design.load` recomputes.
FILE_FIELDS = frozenset(
    {
        "format",
        "params",
        "sigma",
        "X",
        "theta_box",
        "regions",
        "partition",
        "objective",
        "solver",
        "synthesis_time_s",
        "certificate",
        "convention",
        "spec",
        "spec_sha256",
        "min_rate_hz",
        "sha256",
        *SECTIONS,
        *(f"{name}_certificate" for name in SECTIONS),
    }
)
#: The meaning of the stored gains, as :meth:`Design.to_dict` writes it (a file stating another is refused).
CONVENTION = (
    "du = K e, u = sat(u^r - du); e = q_r - q; q = (x, vx, y, vy, theta, omega); "
    "K of a region in itertools.product order over (th1, th2, th3) in {lo, hi}^3"
)
#: Objectives a design file may name: :func:`design`'s, the robust design's and the saturation-aware ones.
OBJECTIVES = (
    "guaranteed_cost",
    "min_gain",
    "feasibility",
    "robust_invariant_set",
    "saturation_avoid",
    "saturation_allow",
    "robust_saturation_avoid",
    "robust_saturation_allow",
)
#: The smallest error [m, m/s, rad, rad/s] that a stored gain may turn into the whole voltage ``u_max``:
#: ``|K_ij| <= u_max / GAIN_RESOLUTION``. A nanometre (nanoradian) is far below any sensor's resolution
#: and below the simulation's own rounding of a position of metres (about 1e-15 m): a gain beyond it
#: saturates every wheel on noise alone, so no design is near it (the paper's largest gain, 157 V/m, is
#: 7.6e7 times below the bound of u_max = 12 V). Virtual actuators' ``M`` and the saturation ``G`` obey it too.
GAIN_RESOLUTION = 1e-9
#: Smallest eigenvalue of a stored Lyapunov matrix: ``sqrt(eig X)`` are the semi-axes of ``e^T X^-1 e <= 1``
#: in the error's units, and 1e-12 is a semi-axis of a micrometre (microradian). Its largest entries are
#: bounded by :data:`~omnilpv.lpv.certificate.MAGNITUDE_BOUND` (1000 km); together they keep ``X^-1``
#: within 1e12, so the checks that invert it stay finite.
LYAPUNOV_MIN_EIG = 1e-12
#: Relative tolerance of the stored ``min_rate_hz``: the proven sampled-data rate is a bisection on
#: ``log h`` to 1e-2 (:func:`omnilpv.lpv.sampled.certified_min_rate`), so a recomputation on another
#: machine may land one step away (a factor e^0.01); twice that is allowed.
MIN_RATE_RTOL = 2e-2


def gain_limit(u_max: float) -> float:
    """Largest magnitude of a stored gain entry [V per unit error] (:data:`GAIN_RESOLUTION`)."""
    return float(u_max) / GAIN_RESOLUTION


def read_gains(where: str, value: Any, *, shape: tuple[int, ...], u_max: float) -> np.ndarray:
    """Gains ``K`` (or ``M``, ``G``) of a design file, each entry within ``+-u_max / GAIN_RESOLUTION``."""
    return file_array(
        where,
        value,
        shape=shape,
        bound=gain_limit(u_max),
        unit="V per unit error",
        why=f"u_max / {GAIN_RESOLUTION:g}: a larger gain turns a nanometre of error into the whole {u_max:g} V",
    )


def lyapunov_matrix(where: str, value: Any, n: int = 6) -> np.ndarray:
    """A stored Lyapunov matrix: ``n x n``, symmetric, entries within the magnitude bound and, when it is
    positive definite, eigenvalues at least :data:`LYAPUNOV_MIN_EIG` (one that is not positive definite is
    left to the certificate, which refuses it with its margin)."""
    X = file_array(where, value, shape=(n, n), why="squared semi-axes of e^T X^-1 e <= 1 in SI units")
    if np.max(np.abs(X - X.T)) > 1e-12 * np.max(np.abs(X)):
        raise DesignFileError(
            f"{where} must be symmetric (V = e^T X^-1 e), got max |X - X^T| = {np.max(np.abs(X - X.T)):.3g}"
        )
    low = float(np.linalg.eigvalsh(X)[0])
    if 0.0 < low < LYAPUNOV_MIN_EIG:
        raise DesignFileError(
            f"{where} has its smallest eigenvalue {low:.3g} below {LYAPUNOV_MIN_EIG:g} (a set "
            "e^T X^-1 e <= 1 narrower than a micrometre): out of range"
        )
    return X


def _read_partition(part: Any) -> CirclePartition:
    check_fields("partition", part, {"name", "n_regions", "offset"}, required=("name",))
    name = part["name"]
    if name == "single":
        return CirclePartition.single()
    n = count("partition.n_regions", part.get("n_regions"), minimum=3, maximum=MAX_REGIONS)
    offset = number("partition.offset", part.get("offset", 0.0), minimum=-2 * math.pi, maximum=2 * math.pi, unit="rad")
    partition = CirclePartition.sectors_of(n, offset=offset)
    if name != partition.name:
        raise DesignFileError(
            f"partition.name {name!r} is not the name of {n} sectors from offset {offset:g} rad ({partition.name!r})"
        )
    return partition


#: Most switching regions a design file may hold (one per degree; the paper uses 4).
MAX_REGIONS = 360


def _read_gains(
    regions: Any, partition: CirclePartition, u_max: float, *, vertices: int = 8, n_wheels: int = 4
) -> np.ndarray:
    if not isinstance(regions, list) or len(regions) != partition.n_regions:
        got = f"{len(regions)} entries" if isinstance(regions, list) else type(regions).__name__
        raise DesignFileError(f"regions must be a list of {partition.n_regions} (one per region), got {got}")
    gains = []
    for r, (region, sector) in enumerate(zip(regions, partition.sectors, strict=True)):
        where = f"regions[{r}]"
        check_fields(where, region, {"theta_interval", "vertices", "K"}, required=("K",))
        # the region's interval and polygon follow from the partition: stated otherwise, they are refused
        fresh = {"theta_interval": [sector.start, sector.stop], "vertices": sector.polygon.vertices.tolist()}
        verify_claims(where, {k: v for k, v in region.items() if k != "K"}, fresh)
        gains.append(read_gains(f"{where}.K", region["K"], shape=(vertices, n_wheels, 6), u_max=u_max))
    return np.array(gains)


def _read_provenance(doc: dict[str, Any]) -> tuple[str, str, float]:
    """``objective``, ``solver`` and ``synthesis_time_s`` (optional; how the design was made, not a claim
    about it, but each within its range)."""
    objective = doc.get("objective", "unknown")
    if objective != "unknown" and objective not in OBJECTIVES:
        raise DesignFileError(f"objective must be one of {', '.join(OBJECTIVES)}, got {_short(objective)}")
    solver = doc.get("solver", "unknown")
    if not isinstance(solver, str) or not 0 < len(solver) <= 64 or not solver.isprintable():
        raise DesignFileError(f"solver must be a name of at most 64 printable characters, got {_short(solver)}")
    time_s = doc.get("synthesis_time_s")
    synthesis_time = math.nan if time_s is None else number("synthesis_time_s", time_s, minimum=0.0, unit="s")
    return objective, solver, synthesis_time


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:60]}..."


def _check_objective(objective: str, sections: dict[str, Any]) -> None:
    """The objective must be the one the sections were made with (a robust file names its own)."""
    if objective == "unknown":
        return
    if "uncertainty" in sections:
        expected: tuple[str, ...] = ("robust_invariant_set",)
        made_by = "its uncertainty section"
    elif "saturation" in sections:
        sat = sections["saturation"]
        expected = (f"{'robust_' if 'uncertainty' in sat else ''}saturation_{sat.get('mode')}",)
        made_by = (
            f"its saturation section (mode {sat.get('mode')!r}{', with uncertainty' if 'uncertainty' in sat else ''})"
        )
    elif "lyapunov" in sections:
        expected = ("min_gain", "feasibility")
        made_by = "its lyapunov section"
    else:
        expected = ("guaranteed_cost", "min_gain", "feasibility")
        made_by = "a nominal design"
    if objective not in expected:
        raise DesignFileError(
            f"objective {objective!r} is not the one {made_by} is made with ({' or '.join(expected)})"
        )


def _verify_stored_spec(doc: dict[str, Any], unchecked: Design) -> None:
    """The file's ``convention``, ``spec`` and ``spec_sha256`` (written for readers of the JSON) must be what
    the design's inputs give."""
    if "convention" in doc:
        verify_claims("convention", doc["convention"], CONVENTION)
    if "spec" in doc:
        verify_claims("spec", doc["spec"], json.loads(json.dumps(unchecked.spec)))
    if "spec_sha256" in doc:
        verify_claims("spec_sha256", doc["spec_sha256"], unchecked.spec_sha256)


def _verify_stored_summary(doc: dict[str, Any], loaded: Design) -> None:
    """The file's ``min_rate_hz`` (written for readers of the JSON) must be the certified design's; the
    certificates are replaced, never compared."""
    if "min_rate_hz" in doc:  # write_json stores an infinite rate as null
        rate = loaded.min_rate_hz
        verify_claims("min_rate_hz", doc["min_rate_hz"], rate if math.isfinite(rate) else None, rtol=MIN_RATE_RTOL)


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
    q = sample_states(co.omega_bar if omega_max is None else omega_max, n_theta, n_omega)
    return _frozen_ring(co, box, partition, q)


def _frozen_ring(co: Coefficients, box: Box, partition: CirclePartition, q: np.ndarray) -> FrozenSamples:
    """The paper's ring's frozen error models (13) at robot states ``q``."""
    th = scheduling_parameters(q, co)
    A, B = error_matrices(th, co)
    return FrozenSamples(region=partition.regions_of(q[:, 4]), gamma=box.coordinates(th[:, :3]), A=A, B=B)


def sample_states(omega_max: float, n_theta: int = 720, n_omega: int = 25) -> np.ndarray:
    """Robot states ``(n_theta * n_omega, 6)`` at rest in translation, on the grid of headings over [0, 2 pi) and
    spins over ``[-omega_max, omega_max]`` that every certificate samples its frozen closed loops on."""
    theta, omega = np.meshgrid(
        np.linspace(0.0, 2.0 * np.pi, n_theta, endpoint=False),
        np.linspace(-omega_max, omega_max, n_omega),
        indexing="ij",
    )
    q = np.zeros(theta.shape + (6,))
    q[..., 4], q[..., 5] = theta, omega
    return q.reshape(-1, 6)


def _check_box_reach(box: Box, reach: Box, omega: float, box_name: str, variables: str) -> None:
    """The vertex LMIs cover only the box: it must hold every scheduling value the robot reaches with
    ``|omega|`` up to the bound the box states (a file whose box was edited smaller on one side would otherwise
    pass on the frozen samples alone, with clipped gains the LMIs never saw)."""
    tol = 2e-9 * (1.0 + np.abs(reach.upper))
    if omega < 0 or np.any(box.lower > reach.lower + tol) or np.any(box.upper < reach.upper - tol):
        raise CertificateError(
            f"design refused: its {box_name} {np.column_stack([box.lower, box.upper]).tolist()} does not contain "
            f"the {variables} for |omega| <= {omega:.6g} rad/s, "
            f"{np.column_stack([reach.lower, reach.upper]).tolist()}; the vertex LMIs would not cover them. Redesign."
        )


def certify_design(
    params: RobotParams, sigma: float, partition: CirclePartition, box: Box, X: np.ndarray, gains: np.ndarray
) -> Certificate:
    """The independent check of item 7: vertex LMIs, X > 0, and the dense frozen sampling."""
    if not is_paper_model(params):
        return _certify_base(params, sigma, partition, box, X, gains)
    co = params.coefficients()
    omega = box_omega(co, box)
    reach = theta_box(co, omega_max=max(omega, 0.0))
    _check_box_reach(box, reach, omega, "theta box", "scheduling parameters (th1, th2, th3) of this robot")
    system = polytopic_system(co, box, partition)
    samples = frozen_samples(co, box, partition, omega_max=omega)
    return certify(system, LMIRegion.halfplane(sigma), X, list(gains), samples=samples)


def _certify_base(
    params: RobotParams, sigma: float, partition: CirclePartition, box: Box, X: np.ndarray, gains: np.ndarray
) -> Certificate:
    """:func:`certify_design` for any base, on its :class:`BaseModel`: the box must hold the scheduling variables
    the robot reaches (for the paper's structure, with ``|omega|`` up to the bound the box states), then the
    vertex LMIs and the frozen closed loops over the heading and that spin, as for the paper's ring."""
    model = base_model(params)
    axes = lpv_coordinates(model)
    if box.lower.shape != (len(axes),):
        raise CertificateError(f"design refused: its box has {box.lower.size} axes, this base schedules {len(axes)}")
    omega = box_spin(params, box)
    reach = lpv_box(model, omega_max=max(omega, 0.0))
    _check_box_reach(box, reach, omega, "box", f"scheduling variables {axes} of this base")
    samples = frozen_at(params, box, partition, sample_states(omega))
    return certify(lpv_system(model, box, partition), LMIRegion.halfplane(sigma), X, list(gains), samples=samples)


def box_spin(params: RobotParams, box: Box) -> float:
    """The largest ``|omega|`` a design's box holds the robot's scheduling variables for: :func:`box_omega` of the
    paper's ring, :func:`~omnilpv.robot.errormodel.lpv_box_omega` of a base with the paper's structure, and the
    base's ``omega_bar`` for the rigid structure (whose box does not depend on the spin)."""
    if is_paper_model(params):
        return box_omega(params.coefficients(), box)
    model = base_model(params)
    return lpv_box_omega(model, box) if model.structure == "paper" else float(model.omega_bar)


def frozen_at(params: RobotParams, box: Box, partition: CirclePartition, q: np.ndarray) -> FrozenSamples:
    """The frozen error models at robot states ``q`` (``(S, 6)``): each state's region, gain coordinates in
    ``box`` and ``A``, ``B`` there, for the paper's ring (its coefficients) or any base (its quasi-LPV model)."""
    q = np.asarray(q, dtype=float)
    if is_paper_model(params):
        return _frozen_ring(params.coefficients(), box, partition, q)
    model = base_model(params)
    th = lpv_scheduling(q, model)
    A, B = lpv_matrices(th, model)
    return FrozenSamples(
        region=partition.regions_of(q[:, 4]), gamma=box.coordinates(th[:, list(lpv_coordinates(model))]), A=A, B=B
    )


def design(
    params: RobotParams | None = None,
    *,
    sigma: float = 0.1,
    partition: str | int | CirclePartition = "symmetric",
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
        ``"symmetric"`` (default: sectors that follow the base's symmetry, :func:`symmetric_sectors`; on the
        paper's ring its four quadrants), ``"quadrants"`` (the paper's four regions, switching at
        ``theta = k pi/2``), an integer ``N >= 3`` of equal sectors, or ``"single"`` (one polytope around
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
    sigma = check_sigma(sigma)
    partition = make_partition(partition, params)  # validates; "symmetric" follows the base's symmetry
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
    part = make_partition(partition, params)
    co = feedforward_model(params)  # the ring's coefficients, or any base's BaseModel
    if duration is None:
        duration = float(getattr(trajectory, "duration", getattr(trajectory, "period", 20.0)))
    duration = number(
        "duration (of the trajectory the promise covers)", duration, minimum=0.0, exclusive=True, maximum=1e5, unit="s"
    )
    samples = feedforward_samples(trajectory, duration=duration)
    path_omega = float(np.max(np.abs(np.asarray(samples["dp"])[2])))
    needed = path_omega + omega_spread  # inside E, |omega| stays below this
    if omega_max is not None:
        omega_bound = omega_max
    elif box_widths.base:  # inside E |omega| stays below what is needed: the box covers that
        omega_bound = needed
    else:
        omega_bound = min(box_widths.omega_bar_max(co.u_max), needed)
    if omega_bound < needed:
        raise ConfigError(
            f"omega_max = {omega_bound:g} rad/s is below the path's |omega| plus omega_spread "
            f"({needed:.4g} rad/s), which the robot may reach inside E"
        )
    box = scheduling_box(params, omega_max=omega_bound)
    system = robust_system(params, box, part, box_widths)
    try:
        found = robust_invariant_design(
            system, co, box_widths, samples, sigma=sigma, heading_spread=heading_spread, omega_spread=omega_spread
        )
    except InfeasibleDesignError as exc:
        raise InfeasibleDesignError(_explain_robust(params, box_widths, part, box, sigma, str(exc))) from None
    solution, alpha, gamma = found["solution"], found["alpha"], found["gamma"]
    X, gains = solution.X, np.array(solution.gains)
    if box_widths.base:  # the level the certificate derives, not the solver's (a tiny one differs in its 6th digit)
        gamma = vertex_attraction_level(system, X, gains, alpha, found["Q"])
    cert = certify_design(params, sigma, part, box, X, gains)
    try:
        promise = invariant_promise(
            X, gains, alpha, gamma, headroom=found["headroom"], heading_spread=heading_spread, omega_spread=omega_spread
        )
    except CertificateError as exc:
        raise InfeasibleDesignError(
            f"{exc}. {_largest_promise(params, box_widths, part, box, samples, sigma, heading_spread, omega_spread)}"
        ) from None
    # the inputs of the promise; certify_uncertainty recomputes the promise and the coefficient box from them
    # and stores those (the solver's gamma is replaced by the one recomputed from X and the gains)
    section: dict[str, Any] = {
        "widths": box_widths.to_dict(),
        "lyapunov": lyapunov,
        "seed": 0,
        "coefficient_box": coefficient_box(box_widths),
        "trajectory": trajectory.to_dict(),
        "duration_s": duration,
        "heading_spread_rad": heading_spread,
        "omega_spread_rad_s": omega_spread,
        "Q": found["Q"].tolist(),
        "promise": {**promise, "statement": promise_statement(box_widths.to_dict(), promise, base=box_widths.base)},
    }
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
    co = feedforward_model(params)
    try:
        scale, gamma = largest_promise_scale(
            robust_system(params, box, part, widths),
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
        f"The largest box found with a promise is the {_shrunk(widths)} shrunk by {scale:.2f} (attraction level "
        f"{gamma:.3g}; bisection at alpha = 2 on one problem), which holds the parameter box of the widths scaled "
        f"by {t:.2f}: {largest}"
    )


def _shrunk(widths: ParameterUncertainty) -> str:
    """What a bisection on the box shrinks: the ring's coefficient box, or a base's vertices (its deviations at the
    corners of the factor box)."""
    return "hull of the uncertainty vertices" if widths.base else "coefficient box"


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
    system = robust_system(params, box, part, widths)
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
        f"{_shrunk(widths)} shrunk by {scale:.2f} (bisection on one problem), which holds the parameter box of the "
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
    ring = is_paper_model(params)
    if not ring and lyapunov != "common":
        raise ConfigError(f"lyapunov={lyapunov!r} is built for the paper's ring; a base of its own takes 'common'")
    box = scheduling_box(params, omega_max=omega_max)
    system = vertex_system(params, box, part)
    Q, R = bryson_weights(params.u_max, error_scales, n_inputs=params.n_wheels)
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
            formulation=formulation,  # type: ignore[arg-type]  # any str: synthesize checks it
            solver=solver,
            gain_bound=max_gain,
        )
    except (InfeasibleDesignError, SolverError) as exc:
        if max_gain is not None:
            _explain_gain_bound(system, part, sigma, max_gain, margin)
        if not ring:
            raise type(exc)(
                f"{exc}; for this base of {params.n_wheels} wheels ({params.structure} structure) try a smaller "
                "sigma, more sectors (partition), or objective='feasibility'"
            ) from None
        # An objective can make the solver stumble on an infeasible problem (numerical
        # error instead of a certificate of infeasibility). The bare LMIs (44)-(45)
        # decide: infeasible there means the specification itself cannot be met.
        try:
            synthesize(
                system,
                region,
                objective="feasibility",
                margin=margin,
                formulation=formulation,  # type: ignore[arg-type]  # any str: synthesize checks it
                solver=solver,
            )
        except InfeasibleDesignError as bare:
            raise InfeasibleDesignError(_infeasibility_reason(params.coefficients(), part, sigma, str(bare))) from None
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
            lyapunov="dilated",
            objective=cast("Literal['min_gain', 'feasibility']", objective),  # _check_lyapunov checked it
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
    assert solution.G is not None  # the dilated condition returns its slack G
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
