"""The exact quasi-LPV error model (13) and its switching polytopic bounds (Section 5): with errors ``e = q_r - q``
and new inputs ``du = u^r - u``, the Coulomb terms cancel because the reference model is scheduled on the robot's
own heading, angular speed and velocity signs, so ``e' = A(th1, th2, th3) e + B(th4, th5) du`` with no
linearisation, ``th4 = sin(theta)``, ``th5 = cos(theta)`` (the equations and their derivation:
docs/theory/model.md, "The error model (13)").
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping

import numpy as np

from ..errors import ConfigError
from ..lpv.polytope import Box
from ..lpv.regions import CirclePartition
from ..lpv.robust import UncertainRegion, UncertainSwitchingSystem
from ..lpv.synthesis import PolytopicRegion, SwitchingPolytopicSystem
from ..validate import number
from .base_uncertainty import (
    BASE_FACTORS,
    BaseParts,
    base_factors,
    check_base_widths,
    distinct_corners,
    interval_ends,
)
from .geometry import WheelLayout
from .model import BaseModel
from .params import PER_WHEEL, Coefficients, RobotParams

__all__ = [
    "scheduling_parameters",
    "state_matrix",
    "input_matrix_lpv",
    "error_matrices",
    "theta_box",
    "box_omega",
    "polytopic_system",
    "UNCERTAIN_PARAMETERS",
    "UNCERTAIN_COEFFICIENTS",
    "ParameterUncertainty",
    "coefficient_vector",
    "coefficients_from_vector",
    "uncertainty_vertices",
    "uncertain_system",
    "true_error_matrices",
    "lpv_scheduling",
    "lpv_coordinates",
    "lpv_box",
    "lpv_box_omega",
    "lpv_state_matrix",
    "lpv_input_matrix",
    "lpv_matrices",
    "lpv_full",
    "lpv_system",
    "base_uncertainty_vertices",
    "base_uncertain_system",
    "base_true_error_matrices",
    "base_vertex_weights",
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


def input_matrix_lpv(th4: float | np.ndarray, th5: float | np.ndarray, co: Coefficients) -> np.ndarray:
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
    return (state_matrix(th[..., 0], th[..., 1], th[..., 2], co), input_matrix_lpv(th[..., 3], th[..., 4], co))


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


def box_omega(co: Coefficients, box: Box) -> float:
    """The angular-speed bound a box was built for (inverse of :func:`theta_box`)."""
    return float(box.upper[1] - abs(co.A11 - co.A22) / 2.0)


def polytopic_system(co: Coefficients, box: Box, partition: CirclePartition) -> SwitchingPolytopicSystem:
    """Vertex systems (41)-(42): ``A`` at the box corners, ``B`` at each region's polygon vertices."""
    corners = box.vertices()
    A_vertices = state_matrix(corners[:, 0], corners[:, 1], corners[:, 2], co)
    regions = []
    for sector in partition.sectors:
        poly = sector.polygon.vertices
        regions.append(PolytopicRegion(A_vertices, input_matrix_lpv(poly[:, 0], poly[:, 1], co)))
    return SwitchingPolytopicSystem(tuple(regions))


# ---------------------------------------------------------------------------------------------
# Parameter uncertainty: the robot you have lies in a box around the nominal one.
# ---------------------------------------------------------------------------------------------

#: Table 1 parameters that may be uncertain (``u_max`` is the controller's own limit, not uncertain).
UNCERTAIN_PARAMETERS = ("Kt", "l", "r", "R", "M", "d", "J", "Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw")
#: Lumped coefficients of (1)-(6) that may be uncertain; every other quantity of the model follows from them.
UNCERTAIN_COEFFICIENTS = ("A11", "A22", "A33", "b", "b3", "K11", "K22", "K33")


def coefficient_vector(co: Coefficients) -> np.ndarray:
    """The uncertain coefficients in :data:`UNCERTAIN_COEFFICIENTS` order."""
    return np.array([getattr(co, name) for name in UNCERTAIN_COEFFICIENTS])


def coefficients_from_vector(vector: np.ndarray, u_max: float) -> Coefficients:
    # mypy cannot count *vector (the 8 coefficients before u_max)
    return Coefficients(*map(float, vector), u_max=u_max)  # type: ignore[misc]


class ParameterUncertainty:
    """Relative half-widths of Table 1 parameters and/or lumped coefficients around a nominal robot.

    A robot of the box has parameters ``p_k (1 + e_k)``, ``|e_k| <= width_k``, and then
    coefficients ``c_j(p) (1 + f_j)``, ``|f_j| <= width_j``. Every coefficient is monotone in
    every parameter (products and quotients of positive numbers), so its range over the box,
    :attr:`lower` and :attr:`upper`, is attained at corners of the parameter box.

    Raises
    ------
    ConfigError
        For an unknown name, a width that is not a finite number in ``[0, 1)``, or a box in
        which the input coefficients ``b``, ``b3`` reach zero (``B`` loses rank).
    """

    def __init__(self, nominal: RobotParams, widths: Mapping[str, float], *, source: str = "uncertainty") -> None:
        if not isinstance(widths, Mapping):
            raise ConfigError(
                f"{source}: expected a table of relative half-widths by parameter name, got {type(widths).__name__}"
            )
        allowed = UNCERTAIN_PARAMETERS + UNCERTAIN_COEFFICIENTS
        unknown = sorted(str(k) for k in widths if k not in allowed)
        if unknown:
            raise ConfigError(
                f"{source}: unknown parameter(s) {', '.join(map(repr, unknown))}; allowed: Table 1 "
                f"parameters {', '.join(UNCERTAIN_PARAMETERS)} or lumped coefficients "
                f"{', '.join(UNCERTAIN_COEFFICIENTS)}"
            )
        checked = {}
        for name in sorted(widths):
            w = number(f"{source}.{name} (relative half-width, in [0, 1))", widths[name], minimum=0.0)
            if w >= 1.0:
                raise ConfigError(f"{source}.{name} (relative half-width) must be in [0, 1), got {w!r}")
            if w > 0:
                checked[name] = w
        self.nominal = nominal
        self.widths = checked
        self.parameter_names = tuple(k for k in UNCERTAIN_PARAMETERS if k in checked)
        self.coefficient_names = tuple(k for k in UNCERTAIN_COEFFICIENTS if k in checked)
        #: a base of its own (not the paper's ring with the paper's structure): its box is in BASE_FACTORS
        self.base = not (nominal.is_paper_ring and nominal.structure == "paper")
        if self.base:
            check_base_widths(tuple(checked), source)
            corners = self.factor_samples(self._corner_factors())
            self.lower, self.upper = corners.min(axis=0), corners.max(axis=0)
            self.center = np.ones(len(BASE_FACTORS))
            return
        corners = self.coefficient_samples(self._corner_factors())
        self.lower, self.upper = corners.min(axis=0), corners.max(axis=0)
        self.center = coefficient_vector(nominal.coefficients())
        for j, name in enumerate(UNCERTAIN_COEFFICIENTS[3:5], start=3):
            if self.lower[j] <= 0.0:
                raise ConfigError(
                    f"{source}: the input coefficient {name} reaches {self.lower[j]:.3g} <= 0 in the "
                    "box, where B(theta) loses rank and the robot cannot be driven: narrow the widths"
                )

    @property
    def is_nominal(self) -> bool:
        return not self.widths

    @property
    def names(self) -> tuple[str, ...]:
        return self.parameter_names + self.coefficient_names

    def to_dict(self) -> dict[str, float]:
        return dict(self.widths)

    def _corner_factors(self) -> np.ndarray:
        """Every corner of the factor box ``1 +- width``, shape ``(2**k, k)`` (names in :attr:`names`)."""
        w = [self.widths[k] for k in self.names]
        if not w:
            return np.ones((1, 0))
        return np.array(list(itertools.product(*[(1.0 - x, 1.0 + x) for x in w])))

    def coefficient_samples(self, factors: np.ndarray) -> np.ndarray:
        """Coefficient vectors ``(S, 8)`` of robots given by their factors ``(S, k)`` (names in :attr:`names`)."""
        factors = np.atleast_2d(np.asarray(factors, dtype=float))
        n_par = len(self.parameter_names)
        out = np.empty((factors.shape[0], len(UNCERTAIN_COEFFICIENTS)))
        coef_cols = [UNCERTAIN_COEFFICIENTS.index(k) for k in self.coefficient_names]
        for s, row in enumerate(factors):
            out[s] = coefficient_vector(self.robot(row[:n_par]).coefficients())
            out[s, coef_cols] *= row[n_par:]
        return out

    @property
    def box_names(self) -> tuple[str, ...]:
        """The names of :attr:`lower` and :attr:`upper`: the ring's coefficients, or a base's factors."""
        return BASE_FACTORS if self.base else UNCERTAIN_COEFFICIENTS

    def factor_samples(self, factors: np.ndarray) -> np.ndarray:
        """A base's :data:`BASE_FACTORS` ``(S, 10)`` of robots given by their parameter factors ``(S, k)``."""
        factors = np.atleast_2d(np.asarray(factors, dtype=float))
        return np.array([base_factors(dict(zip(self.parameter_names, row, strict=True))) for row in factors])

    def robot(self, parameter_factors: np.ndarray) -> RobotParams:
        """The robot whose Table 1 parameters are the nominal ones times ``parameter_factors``; on a base, a
        wheel's own ``Kt, l, r, R`` scale with the robot's (one factor for every wheel)."""
        factor = {name: float(f) for name, f in zip(self.parameter_names, parameter_factors, strict=False)}
        values: dict[str, object] = {name: getattr(self.nominal, name) * f for name, f in factor.items()}
        layout = self.nominal.layout
        if layout is not None and any(k in factor for k in PER_WHEEL):
            values["layout"] = WheelLayout(
                tuple(
                    dataclasses.replace(
                        w, **{k: getattr(w, k) * f for k, f in factor.items() if k in PER_WHEEL and getattr(w, k)}
                    )
                    for w in layout.wheels
                )
            )
        return dataclasses.replace(self.nominal, **values)  # type: ignore[arg-type]

    def sample_factors(self, n: int, *, seed: int = 0, max_corners: int = 256) -> np.ndarray:
        """``n`` robots of the box as factors ``(n, k)``: corners first (at most ``max_corners``), then uniform."""
        rng = np.random.default_rng(seed)
        corners = self._corner_factors()
        if len(corners) > max_corners:
            corners = corners[rng.choice(len(corners), max_corners, replace=False)]
        corners = corners[:n]
        w = np.array([self.widths[k] for k in self.names])
        interior = 1.0 + rng.uniform(-1.0, 1.0, size=(n - len(corners), len(w))) * w
        return np.vstack([corners, interior])

    def omega_bar_max(self, u_max: float) -> float:
        """Largest ``omega_bar`` of any robot of the box (interval bound, for the ``th2, th3`` box of the ring)."""
        if self.base:
            raise ValueError("omega_bar_max: the interval bound is the ring's; a base's box is in its factors")
        j = {k: i for i, k in enumerate(UNCERTAIN_COEFFICIENTS)}
        return abs((4.0 * self.upper[j["b3"]] * u_max + self.upper[j["K33"]]) / self.upper[j["A33"]])


def uncertainty_vertices(
    co: Coefficients, uncertainty: ParameterUncertainty
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices ``(dA_u, T_u)`` of the model mismatch of (13), shapes ``(U, 6, 6)``, and their Lyapunov index.

    With the true coefficients ``A11 + dA11`` etc. and the gain scheduled on the nominal
    ``theta`` of (13), ``A_true = A(theta_nominal) + dA(theta)`` where the velocity block of ``dA``
    is ``R(theta) diag(dA11, dA22) R(theta)^T = m I + rho [[cos 2t, sin 2t], [sin 2t, -cos 2t]]``
    (``m = (dA11 + dA22)/2``, ``rho = (dA11 - dA22)/2``) and ``dA[5, 5] = dA33``; the point
    ``rho (cos 2t, sin 2t)`` lies in a disk, covered by a square. ``B_true(theta) =
    diag(1, lb, 1, lb, 1, lb3) B(theta)``, ``lb = b_true / b``, ``lb3 = b3_true / b3``. The coefficients
    range over :attr:`ParameterUncertainty.lower` .. ``upper`` independently (their interval hull).
    The point on the square turns with the heading, so it is not a constant parameter: vertices that
    differ only there share a Lyapunov index (for a parameter-dependent Lyapunov matrix).
    """
    nominal = coefficient_vector(co)
    lo, hi = uncertainty.lower - nominal, uncertainty.upper - nominal
    m_values = interval_ends(0.5 * (lo[0] + lo[1]), 0.5 * (hi[0] + hi[1]))
    rho = 0.5 * max(abs(lo[0] - hi[1]), abs(hi[0] - lo[1]))
    square = [(0.0, 0.0)] if rho <= 0 else list(itertools.product((-rho, rho), repeat=2))
    a33 = interval_ends(lo[2], hi[2])
    lb = interval_ends(uncertainty.lower[3] / nominal[3], uncertainty.upper[3] / nominal[3])
    lb3 = interval_ends(uncertainty.lower[4] / nominal[4], uncertainty.upper[4] / nominal[4])
    dA, T, index = [], [], []
    constant = list(itertools.product(m_values, a33, lb, lb3))
    for (m, d33, b_, b3_), (p, q) in itertools.product(constant, square):
        D = np.zeros((6, 6))
        D[np.ix_([1, 3], [1, 3])] = m * np.eye(2) + np.array([[p, q], [q, -p]])
        D[5, 5] = d33
        dA.append(D)
        T.append(np.diag([1.0, b_, 1.0, b_, 1.0, b3_]))
        index.append(constant.index((m, d33, b_, b3_)))
    return np.array(dA), np.array(T), np.array(index)


def uncertain_system(
    co: Coefficients, box: Box, partition: CirclePartition, uncertainty: ParameterUncertainty
) -> UncertainSwitchingSystem:
    """The vertex systems (41)-(42) with the mismatch vertices of :func:`uncertainty_vertices` in every region."""
    nominal = polytopic_system(co, box, partition)
    dA, T, index = uncertainty_vertices(co, uncertainty)
    return UncertainSwitchingSystem(tuple(UncertainRegion(r.A, r.B, dA, T, index) for r in nominal.regions))


def true_error_matrices(
    q: np.ndarray, co_nominal: Coefficients, co_true: Coefficients
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, theta_nominal)`` of the error dynamics of a robot with coefficients ``co_true``
    controlled with the nominal model: ``A`` and ``B`` at the robot's own coefficients (13), the
    scheduling parameters (on which the gain is scheduled) at the nominal ones. Stacks ``(..., 6)``."""
    th_true = scheduling_parameters(q, co_true)
    A, B = error_matrices(th_true, co_true)
    return A, B, scheduling_parameters(q, co_nominal)


# ---------------------------------------------------------------------------------------------
# Any base: the error model (13) of a BaseModel, its scheduling variables and polytope.
# ---------------------------------------------------------------------------------------------


def lpv_scheduling(q: np.ndarray, model: BaseModel) -> np.ndarray:
    """The scheduling variables ``(th1, ..., th5)`` of any base at robot states ``q`` (``(..., 6)``).

    ``th1`` and ``th2, th3`` are the world-frame velocity block's ``[0, 0]``, ``[0, 1]`` and ``[1, 0]``
    (``th2 = th3`` for the rigid structure, which has no ``omega`` there), ``th4, th5 = sin, cos theta``.
    For the paper's ring they are the parameters below (13), computed with the same arithmetic.
    """
    q = np.asarray(q, dtype=float)
    theta, omega = q[..., 4], q[..., 5]
    s, c = np.sin(theta), np.cos(theta)
    (a11, a12, _), (_, a22, _), _ = model.P
    th1 = a11 * c**2 + a22 * s**2
    cross = (a11 - a22) * s * c
    if a12 != 0.0:
        th1 = th1 - 2.0 * a12 * s * c
        cross = cross + a12 * (c**2 - s**2)
    if model.structure == "paper":
        return np.stack([th1, cross - omega, cross + omega, s, c], axis=-1)
    return np.stack([th1, cross, cross, s, c], axis=-1)


def lpv_coordinates(model: BaseModel) -> tuple[int, ...]:
    """Which scheduling variables the state matrix ``A`` depends on: the axes of the design's box.

    ``th1`` unless the translation damping is isotropic; ``th2, th3`` for the paper's structure (they
    carry ``omega``), ``th2`` alone for the rigid one (``th3 = th2``) unless it is isotropic; ``th4, th5``
    where translation and rotation are coupled.
    """
    axes: list[int] = [] if model.isotropic else [0]
    if model.structure == "paper":
        axes += [1, 2]
    elif not model.isotropic:
        axes.append(1)
    if model.coupled:
        axes += [3, 4]
    return tuple(axes)


def _spread(model: BaseModel) -> tuple[float, float, float]:
    """``(lo1, hi1, half)``: the range of ``th1`` and the half-width of the ``cross`` term over headings."""
    (a11, a12, _), (_, a22, _), _ = model.P
    if a12 == 0.0:
        return min(a11, a22), max(a11, a22), abs(a11 - a22) / 2.0
    rho = math.hypot((a11 - a22) / 2.0, a12)
    mid = (a11 + a22) / 2.0
    return mid - rho, mid + rho, rho


def lpv_box(model: BaseModel, *, omega_max: float | None = None) -> Box:
    """Bounds of the scheduling variables of :func:`lpv_coordinates` (for the paper's ring: :func:`theta_box`).

    ``th1`` over ``[mid - rho, mid + rho]`` (``[min, max]`` of the diagonal for an axis-aligned damping),
    ``th2, th3`` over ``+-(rho + omega_max)`` (``+-rho`` for the rigid structure), ``th4, th5`` over
    ``[-1, 1]``. The default ``omega_max`` is :attr:`BaseModel.omega_bar`.
    """
    w = model.omega_bar if omega_max is None else float(omega_max)
    lo1, hi1, half = _spread(model)
    bounds = {0: (lo1, hi1), 3: (-1.0, 1.0), 4: (-1.0, 1.0)}
    if model.structure == "paper":
        bounds[1] = bounds[2] = (-half - w, half + w)
    else:
        bounds[1] = (-half, half)
    axes = lpv_coordinates(model)
    return Box(np.array([bounds[k][0] for k in axes]), np.array([bounds[k][1] for k in axes]))


def lpv_box_omega(model: BaseModel, box: Box) -> float:
    """The angular-speed bound a box was built for (inverse of :func:`lpv_box`; 0 for the rigid structure)."""
    if model.structure != "paper":
        return 0.0
    return float(box.upper[lpv_coordinates(model).index(1)] - _spread(model)[2])


def lpv_state_matrix(th: np.ndarray, model: BaseModel) -> np.ndarray:
    """``A(theta)`` of the error model of any base at full scheduling vectors ``th`` (``(..., 5)``)."""
    th = np.asarray(th, dtype=float)
    P = model.P
    A = np.zeros(th.shape[:-1] + (6, 6))
    A[..., 0, 1] = 1.0
    A[..., 1, 1], A[..., 1, 3] = th[..., 0], th[..., 1]
    A[..., 2, 3] = 1.0
    A[..., 3, 1], A[..., 3, 3] = th[..., 2], P[0, 0] + P[1, 1] - th[..., 0]
    A[..., 4, 5] = 1.0
    A[..., 5, 5] = P[2, 2]
    if model.coupled:
        s, c = th[..., 3], th[..., 4]
        A[..., 1, 5] = c * P[0, 2] - s * P[1, 2]
        A[..., 3, 5] = s * P[0, 2] + c * P[1, 2]
        A[..., 5, 1] = c * P[2, 0] - s * P[2, 1]
        A[..., 5, 3] = s * P[2, 0] + c * P[2, 1]
    return A


def lpv_input_matrix(th4: np.ndarray, th5: np.ndarray, model: BaseModel) -> np.ndarray:
    """``B(theta)`` of any base: linear in ``th4 = sin``, ``th5 = cos`` (shape ``(..., 6, N)``)."""
    s, c = np.broadcast_arrays(np.asarray(th4, dtype=float), np.asarray(th5, dtype=float))
    bx, by, bw = model.Bb
    B = np.zeros(s.shape + (6, model.n_wheels))
    B[..., 1, :] = c[..., None] * bx - s[..., None] * by
    B[..., 3, :] = s[..., None] * bx + c[..., None] * by
    B[..., 5, :] = bw
    return B


def lpv_matrices(th: np.ndarray, model: BaseModel) -> tuple[np.ndarray, np.ndarray]:
    """``(A(theta), B(theta))`` of any base at full scheduling vectors ``th`` (``(..., 5)``)."""
    th = np.asarray(th, dtype=float)
    return lpv_state_matrix(th, model), lpv_input_matrix(th[..., 3], th[..., 4], model)


def lpv_full(points: np.ndarray, model: BaseModel) -> np.ndarray:
    """Full scheduling vectors ``(..., 5)`` of points of the box (``(..., k)``, axes :func:`lpv_coordinates`):
    an axis the box leaves out takes its constant (``th1`` of an isotropic base), ``th3 = th2`` for the rigid
    structure, ``sin, cos = 0`` where nothing depends on them."""
    points = np.asarray(points, dtype=float)
    full = np.zeros(points.shape[:-1] + (5,))
    full[..., 0] = model.P[0, 0]
    for j, k in enumerate(lpv_coordinates(model)):
        full[..., k] = points[..., j]
    if model.structure != "paper":
        full[..., 2] = full[..., 1]
    return full


def lpv_system(model: BaseModel, box: Box, partition: CirclePartition) -> SwitchingPolytopicSystem:
    """Vertex systems (41)-(42) of any base: ``A`` at the box corners, ``B`` at each region's polygon vertices."""
    A_vertices = lpv_state_matrix(lpv_full(box.vertices(), model), model)
    regions = []
    for sector in partition.sectors:
        poly = sector.polygon.vertices
        regions.append(PolytopicRegion(A_vertices, lpv_input_matrix(poly[:, 0], poly[:, 1], model)))
    return SwitchingPolytopicSystem(tuple(regions))


# ---------------------------------------------------------------------------------------------
# Any base with an uncertainty box: the mismatch of its error model at every scheduling vertex.
# ---------------------------------------------------------------------------------------------

#: The factors that change ``A`` and ``B`` (the Coulomb ones enter the feedforward's mismatch alone).
_MATRIX_FACTORS = np.array([True] * 7 + [False] * 3)


def _turning(model: BaseModel, full: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(cos 2 theta, sin 2 theta)`` and ``(cos theta, sin theta)`` as affine functions of the scheduling variables,
    at full scheduling vectors ``(N, 5)``: the translation block gives ``th1 - mid = a C2 - b S2`` and ``cross = a S2
    + b C2`` (``a = (P00 - P11) / 2``, ``b = P01``; ``cross = (th2 + th3) / 2``), solved where the base is not
    isotropic; ``th5, th4`` are the heading's cosine and sine where the base is coupled. ``nan`` where the box has
    no such axis."""
    P = model.P
    a, b, mid = (P[0, 0] - P[1, 1]) / 2.0, P[0, 1], (P[0, 0] + P[1, 1]) / 2.0
    double = np.full((full.shape[0], 2), np.nan)
    if not _nearly_isotropic(model):
        rhs = np.stack([full[:, 0] - mid, 0.5 * (full[:, 1] + full[:, 2])], axis=-1)
        double = np.linalg.solve(np.array([[a, -b], [b, a]]), rhs.T).T
    single = np.stack([full[:, 4], full[:, 3]], axis=-1) if model.coupled else np.full((full.shape[0], 2), np.nan)
    return double, single


def _world_deviation(d: np.ndarray, double: np.ndarray, single: np.ndarray) -> np.ndarray:
    """``dA`` (6 x 6) of deviations ``d`` (:data:`~omnilpv.robot.base_uncertainty.BASE_DEVIATIONS`) seen in the world
    frame, ``T dP T^T`` on the velocity rows, at heading features ``(C2, S2)`` and ``(c, s)``."""
    d00, d01, d11, d02, d12, d20, d21, d22 = d[:8]
    m, p, q = 0.5 * (d00 + d11), 0.5 * (d00 - d11), d01
    C2, S2 = double
    D = np.zeros((6, 6))
    D[1, 1], D[1, 3] = m + p * C2 - q * S2, p * S2 + q * C2
    D[3, 1], D[3, 3] = D[1, 3], m - p * C2 + q * S2
    D[5, 5] = d22
    if d02 or d12 or d20 or d21:
        c, s = single
        D[1, 5], D[3, 5] = c * d02 - s * d12, s * d02 + c * d12
        D[5, 1], D[5, 3] = c * d20 - s * d21, s * d20 + c * d21
    return D


#: A translation damping whose anisotropy is below this share of its mean turns its box's ``th1`` coordinate too
#: little to tell the heading by: ``(cos 2 theta, sin 2 theta)`` solved from it would amplify rounding (a symmetric
#: layout with ``Bv = Bvn`` has an anisotropy of 1e-15).
_NEARLY_ISOTROPIC = 1e-6


def _nearly_isotropic(model: BaseModel) -> bool:
    lo, hi, rho = _spread(model)
    return model.isotropic or rho <= _NEARLY_ISOTROPIC * abs(0.5 * (lo + hi))


def _matrix_deviations(parts: BaseParts, uncertainty: ParameterUncertainty) -> np.ndarray:
    """The deviations ``(U0, 13)`` at the corners of the factor box that change ``A`` and ``B``."""
    return parts.deviations(distinct_corners(uncertainty.lower, uncertainty.upper, _MATRIX_FACTORS))


def _square_cover(model: BaseModel, devs: np.ndarray) -> bool:
    """Whether ``(cos 2 theta, sin 2 theta)`` needs the square: a base (nearly) isotropic, whose box has no coordinate
    that turns at ``2 theta`` well enough, and whose mismatch (``devs``) is not isotropic at some corner."""
    return _nearly_isotropic(model) and bool(np.any(np.abs(devs[:, 0] - devs[:, 2]) + np.abs(devs[:, 1]) > 0.0))


def base_uncertainty_vertices(
    parts: BaseParts, box: Box, uncertainty: ParameterUncertainty
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``dA`` at every scheduling vertex and uncertainty vertex ``(N, U, 6, 6)``, ``T`` ``(U, 6, 6)`` and their
    Lyapunov index, for a base (docs/theory/wheel-layouts.md, "Robust designs of a base").

    A robot of the box has ``A_true = A(theta) + T dP T^T`` and ``B_true = diag(1, lambda, 1, lambda, 1, lambda3)
    B(theta)``, multi-affine in the factors, so the corners of the factor box are the uncertainty vertices. ``T dP
    T^T`` turns with the heading as ``A`` does: at each scheduling vertex it is the affine function of the box's
    coordinates that equals it on the robot's path (:func:`_turning`), so the vertex combination that gives the
    robot's ``A`` gives its mismatch too. Where the box has no coordinate for the turning (an isotropic base whose
    mismatch is not), ``(cos 2 theta, sin 2 theta)`` is covered by the square of side 2 and its four corners share
    one Lyapunov index, as they do not stay put.
    """
    devs = _matrix_deviations(parts, uncertainty)  # (U0, 13)
    full = lpv_full(box.vertices(), parts.model)
    double, single = _turning(parts.model, full)
    if _square_cover(parts.model, devs):  # no coordinate turns at 2 theta well enough, but the mismatch does
        doubles = [np.broadcast_to(np.array(c), double.shape) for c in itertools.product((-1.0, 1.0), repeat=2)]
    elif _nearly_isotropic(parts.model):  # nothing of the mismatch turns at 2 theta
        doubles = [np.zeros_like(double)]
    else:
        doubles = [double]
    if not parts.model.coupled:
        if np.any(devs[:, 3:7]):
            raise AssertionError("a base without coupling has a coupled mismatch: the back-EMF split is wrong")
        single = np.zeros_like(single)
    n_vertex = full.shape[0]
    dA = np.zeros((n_vertex, len(devs) * len(doubles), 6, 6))
    T, index = [], []
    for u, (d, turned) in enumerate(itertools.product(devs, doubles)):
        for i in range(n_vertex):
            dA[i, u] = _world_deviation(d, turned[i], single[i])
        T.append(np.diag([1.0, 1.0 + d[8], 1.0, 1.0 + d[8], 1.0, 1.0 + d[9]]))
        index.append(u // len(doubles))
    return dA, np.array(T), np.array(index)


def base_uncertain_system(
    parts: BaseParts, box: Box, partition: CirclePartition, uncertainty: ParameterUncertainty
) -> UncertainSwitchingSystem:
    """The vertex systems of a base (:func:`lpv_system`) with the mismatch of :func:`base_uncertainty_vertices`."""
    nominal = lpv_system(parts.model, box, partition)
    dA, T, index = base_uncertainty_vertices(parts, box, uncertainty)
    return UncertainSwitchingSystem(tuple(UncertainRegion(r.A, r.B, dA, T, index) for r in nominal.regions))


def base_true_error_matrices(
    q: np.ndarray, nominal: BaseModel, true: BaseModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`true_error_matrices` of a base: ``A``, ``B`` at the robot's own model, the scheduling variables (on
    which the gain is scheduled) at the nominal one. Stacks ``(..., 6)``."""
    A, B = lpv_matrices(lpv_scheduling(q, true), true)
    return A, B, lpv_scheduling(q, nominal)


def base_vertex_weights(
    parts: BaseParts, uncertainty: ParameterUncertainty, factors: np.ndarray, theta: np.ndarray
) -> np.ndarray:
    """The weights ``(S, U)`` of the uncertainty vertices of :func:`base_uncertainty_vertices` that give robots of
    factors ``(S, 10)`` at headings ``theta`` ``(S,)``: the multilinear interpolation of each factor between the ends
    of its interval (the model is multi-affine in them), times, where the square covers ``(cos 2 theta, sin 2
    theta)``, the bilinear weights of that point in the square."""
    factors, theta = np.atleast_2d(factors), np.atleast_1d(theta)
    weights = np.ones((len(factors), 1))
    for k in np.flatnonzero(_MATRIX_FACTORS):
        ends = interval_ends(uncertainty.lower[k], uncertainty.upper[k])
        if len(ends) == 1:
            continue
        t = (factors[:, k] - ends[0]) / (ends[1] - ends[0])
        weights = (weights[:, :, None] * np.stack([1.0 - t, t], axis=-1)[:, None, :]).reshape(len(factors), -1)
    if _square_cover(parts.model, _matrix_deviations(parts, uncertainty)):
        C2, S2 = np.cos(2.0 * theta), np.sin(2.0 * theta)
        square = np.stack([(1 - C2) * (1 - S2), (1 - C2) * (1 + S2), (1 + C2) * (1 - S2), (1 + C2) * (1 + S2)], -1) / 4
        weights = (weights[:, :, None] * square[:, None, :]).reshape(len(factors), -1)
    return weights
