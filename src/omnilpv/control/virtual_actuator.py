"""Switching quasi-LPV virtual actuators: hide a faulty wheel from the unchanged nominal controller.

After Rotondo, Puig, Nejjari and Romera (IEEE Trans. Ind. Electronics, 2015). With a fault,
the robot's input matrix becomes ``B_f(theta) = B(theta) diag(gamma)`` (plus the known
extra voltage ``c`` of :mod:`omnilpv.robot.faults` on the nominal column: a stuck wheel's
voltage, the back-EMF a lost wheel no longer brakes with). The virtual actuator sits between
the nominal controller's command ``u_c`` and the plant::

    u_f      = N (u_c - c) - M(vartheta) x_D
    x_D'     = (A(vartheta) + B_f M(vartheta)) x_D + (B - B_f N) u_c
    e_c      = e - x_D          (the error the nominal controller sees)

Derivation: with ``x_D = x_c - x`` the gap between a *virtual* healthy robot ``x_c`` driven
by ``u_c`` and the real one, ``x_D' = A x_D + B u_c - (B_f u_f + B c)``; the law above turns
this into the second line. (The sign of ``M`` is the one that makes ``A + B_f M`` the matrix
the LMIs place; with ``u_f = N u_c + M x_D`` the gap would obey ``A - B_f M``.) The virtual
robot obeys the nominal model *exactly*, so the nominal certificate covers ``e_c``; the real
error is ``e = e_c + x_D``.

**Exact hiding.** ``N = (B0 diag(gamma))^+ B0`` with ``B0`` the input matrix in the robot's
frame: ``B(theta)`` is ``B0`` with its translation rows rotated by ``theta``, so ``N`` is
constant, and ``B_f N = B`` holds for every ``theta`` exactly when ``B0 diag(gamma)`` keeps
rank 3, i.e. when **at most one wheel is lost** (any three of the four columns span the
accelerations: e.g. ``B_0 = B_1 - B_2 + B_3``). With two wheels lost the rank drops to 2
(wheels 0 and 2 lost: no force along the robot's normal) and no ``N`` hides the fault;
:func:`hiding_matrix` reports the residual ``||B - B_f N||``.

**Certified.** ``M(vartheta)`` is designed by the same LMIs (44)-(45) as the nominal gains, in
the same switching polytopes and the same region ``Re z < -sigma``, with the faulty vertex
input matrices ``B_w diag(gamma_v)`` (``gamma`` of the faulty wheel at both ends of its
interval: ``B_f`` is bilinear in the polytope coordinates and ``gamma``, so the vertex LMIs
cover the interval exactly). :func:`certify_virtual_actuator` re-checks it independently:
the vertex LMIs and ``X > 0``, the frozen samples of the true parameter set, and the frozen
eigenvalues of the *combined* loop (nominal controller, virtual actuator and faulty plant,
a 12-state block-triangular matrix) over the samples and the fault interval.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import CertificateError, ConfigError
from ..lpv.certificate import Certificate, FrozenSamples, certify
from ..lpv.lmiregion import LMIRegion
from ..lpv.synthesis import PolytopicRegion, SwitchingPolytopicSystem, synthesize
from ..robot.errormodel import input_matrix_lpv, polytopic_system
from ..robot.params import Coefficients
from ..validate import number
from .design import Design, _box_omega, bryson_weights, frozen_samples

__all__ = ["VirtualActuator", "design_virtual_actuator", "certify_virtual_actuator", "hiding_matrix",
           "body_input_matrix", "virtual_actuator_bank", "VA_KINDS"]

#: Fault classes of a bank: ``lost`` (gamma = 0, also a stuck wheel), ``reversed`` (-1),
#: ``partial`` (gamma in [0.2, 1]).
VA_KINDS = {"lost": (0.0, 0.0), "reversed": (-1.0, -1.0), "partial": (0.2, 1.0)}


def body_input_matrix(co: Coefficients) -> np.ndarray:
    """``B0``: the rows (vx', vy', omega') of ``B(theta)`` (13) at ``theta = 0``, shape (3, 4)."""
    return input_matrix_lpv(0.0, 1.0, co)[[1, 3, 5]]


def _gamma_vector(wheel: int, gamma: float) -> np.ndarray:
    g = np.ones(4)
    g[wheel] = gamma
    return g


def hiding_matrix(gamma: np.ndarray, co: Coefficients, *, rank_tol: float = 1e-9) -> tuple[np.ndarray, float]:
    """``N = (B0 diag(gamma))^+ B0`` and the hiding residual ``max |B0 - B0 diag(gamma) N|``.

    The residual is zero (to rounding) exactly when ``B0 diag(gamma)`` has rank 3; then
    ``B_f(theta) N = B(theta)`` at every heading.
    """
    gamma = np.asarray(gamma, dtype=float)
    if gamma.shape != (4,) or not np.all(np.isfinite(gamma)) or np.any(np.abs(gamma) > 1.0):
        raise ConfigError(f"gamma must be 4 effectiveness values in [-1, 1], got {gamma!r}")
    B0 = body_input_matrix(co)
    Bf = B0 * gamma
    N = np.linalg.pinv(Bf, rcond=rank_tol) @ B0
    return N, float(np.max(np.abs(B0 - Bf @ N)))


@dataclass(frozen=True, eq=False)
class VirtualActuator:
    """A certified virtual actuator for one wheel's fault class.

    Attributes
    ----------
    wheel : int
        The faulty wheel.
    gamma : (float, float)
        The interval of its effectiveness that ``M`` is certified for.
    X : (6, 6)
        Common Lyapunov matrix of ``A + B_f M``.
    gains : (R, 8, 4, 6)
        Vertex gains ``M_i^(r)`` in the layout of :attr:`Design.gains` (same box, same regions).
    certificate : Certificate
        The vertex LMIs and frozen samples of ``A + B_f M``.
    loop : dict
        The combined loop's frozen check (:func:`certify_virtual_actuator`).
    """

    wheel: int
    gamma: tuple[float, float]
    X: np.ndarray
    gains: np.ndarray
    certificate: Certificate
    loop: dict[str, Any] = field(default_factory=dict)

    def hiding(self, gamma: float, co: Coefficients) -> tuple[np.ndarray, float]:
        """``N`` and its residual for the wheel's estimated effectiveness ``gamma``."""
        return hiding_matrix(_gamma_vector(self.wheel, gamma), co)

    def to_dict(self) -> dict[str, Any]:
        return {"wheel": self.wheel, "gamma": list(self.gamma), "X": self.X.tolist(), "M": self.gains.tolist(),
                "certificate": self.certificate.to_dict(), "loop": self.loop}


def _faulty_system(design: Design, wheel: int, gammas: tuple[float, ...]) -> SwitchingPolytopicSystem:
    nominal = polytopic_system(design.coefficients, design.box, design.partition)
    regions = []
    for reg in nominal.regions:
        B = np.concatenate([reg.B * _gamma_vector(wheel, g) for g in gammas])
        regions.append(PolytopicRegion(reg.A, B))
    return SwitchingPolytopicSystem(tuple(regions))


def _interval(gamma: float | tuple[float, float]) -> tuple[float, float]:
    lo, hi = (gamma, gamma) if np.isscalar(gamma) else tuple(gamma)  # type: ignore[misc]
    lo = number("virtual actuator gamma (lower end)", lo, minimum=-1.0, maximum=1.0)
    hi = number("virtual actuator gamma (upper end)", hi, minimum=-1.0, maximum=1.0)
    if lo > hi or (lo < 0.0 < hi):
        raise ConfigError(f"virtual actuator gamma interval must be ordered and not contain both signs "
                          f"(B_f would pass through a lost wheel inside it), got [{lo:g}, {hi:g}]")
    return lo, hi


def _nominal_samples(design: Design, n_theta: int, n_omega: int) -> FrozenSamples:
    co = design.coefficients
    return frozen_samples(co, design.box, design.partition, n_theta=n_theta, n_omega=n_omega,
                          omega_max=_box_omega(co, design.box))


def design_virtual_actuator(design: Design, wheel: int, gamma: float | tuple[float, float] = 0.0, *,
                            margin: float = 1e-6) -> VirtualActuator:
    """Design and certify ``M(vartheta)`` for wheel ``wheel`` with effectiveness in ``gamma``.

    Same LMIs, polytopes, region ``Re z < -sigma`` and Bryson weights as the nominal
    ``design``. A lost wheel's row of ``M`` multiplies a zero column of ``B_f``: it is set
    to zero (the wheel gets no command), which changes nothing in ``A + B_f M``.

    Raises
    ------
    InfeasibleDesignError, CertificateError
        As :func:`omnilpv.design`.
    """
    if not isinstance(design, Design):
        raise ConfigError(f"design must be an omnilpv Design, got {type(design).__name__}")
    if isinstance(wheel, bool) or not isinstance(wheel, (int, np.integer)) or not 0 <= wheel < 4:
        raise ConfigError(f"wheel must be an integer in 0..3, got {wheel!r}")
    lo, hi = _interval(gamma)
    gammas = (lo,) if lo == hi else (lo, hi)
    system = _faulty_system(design, int(wheel), gammas)
    Q, R = bryson_weights(design.coefficients.u_max)
    solution = synthesize(system, LMIRegion.halfplane(design.sigma), objective="guaranteed_cost",
                          state_weight=Q, input_weight=R, margin=margin)
    gains = np.array(solution.gains)
    if lo == hi == 0.0:
        gains[:, :, wheel, :] = 0.0
    va = VirtualActuator(int(wheel), (lo, hi), solution.X, gains, certificate=Certificate(
        0.0, np.nan, np.nan, 0, 0, np.nan, np.nan, np.nan))
    return certify_virtual_actuator(design, va)


def certify_virtual_actuator(design: Design, va: VirtualActuator, *, n_theta: int = 360, n_omega: int = 13,
                             n_gamma: int = 3) -> VirtualActuator:
    """Re-check a virtual actuator from its numbers alone; returns it with the fresh certificates.

    1. ``X > 0`` and the vertex LMIs of ``A + B_f M`` at both ends of the gamma interval,
       and the dense frozen samples of the true parameter set (:func:`omnilpv.lpv.certify`).
    2. The combined loop at every sample and ``n_gamma`` values of gamma: the state
       ``(e_c, x_D)`` obeys ``[[A + B K, 0], [-(B - B_f N) K, A + B_f M]]``; its eigenvalues
       (computed in NumPy, no LMI involved) must lie in ``Re z < -sigma``, and
       ``B - B_f N`` must vanish (exact hiding).

    Raises
    ------
    CertificateError
        When any check fails.
    """
    lo, hi = va.gamma
    gammas = (lo,) if lo == hi else (lo, hi)
    system = _faulty_system(design, va.wheel, gammas)
    region = LMIRegion.halfplane(design.sigma)
    co = design.coefficients
    cert = None
    worst_real, worst_abs, worst_hiding = -np.inf, 0.0, 0.0
    base = _nominal_samples(design, n_theta, n_omega)
    K = np.einsum("si,simn->smn", base.gamma, design.gains[base.region])
    M = np.einsum("si,simn->smn", base.gamma, va.gains[base.region])
    closed_nominal = base.A + base.B @ K
    for g in np.linspace(lo, hi, n_gamma if hi > lo else 1):
        g_vec = _gamma_vector(va.wheel, float(g))
        samples = FrozenSamples(region=base.region, gamma=base.gamma, A=base.A, B=base.B * g_vec)
        c = certify(system, region, va.X, list(va.gains), samples=samples, raise_on_failure=False)
        if cert is None or not c.passed or c.max_sampled_pole_margin > cert.max_sampled_pole_margin:
            cert = c
        N, residual = hiding_matrix(g_vec, co)
        worst_hiding = max(worst_hiding, residual, float(np.max(np.abs(base.B - samples.B @ N))))
        top = np.concatenate([closed_nominal, np.zeros_like(base.A)], axis=2)
        bottom = np.concatenate([-(base.B - samples.B @ N) @ K, base.A + samples.B @ M], axis=2)
        eig = np.linalg.eigvals(np.concatenate([top, bottom], axis=1))
        worst_real = max(worst_real, float(np.max(eig.real)))
        worst_abs = max(worst_abs, float(np.max(np.abs(eig))))
    assert cert is not None
    loop = {"max_real_part": worst_real, "required_real_part": -design.sigma, "max_abs_eig": worst_abs,
            "max_hiding_residual": worst_hiding, "n_samples": int(cert.n_samples) * (n_gamma if hi > lo else 1),
            "passed": bool(worst_real < -design.sigma and worst_hiding < 1e-9 and cert.passed)}
    if not loop["passed"]:
        raise CertificateError(
            f"virtual actuator for wheel {va.wheel}, gamma in [{lo:g}, {hi:g}] refused: combined-loop max real part "
            f"{worst_real:.4g} (must be < {-design.sigma:g}), hiding residual {worst_hiding:.3g} (must be ~0), "
            f"LMI certificate {'passed' if cert.passed else 'failed'}; do not use it")
    return VirtualActuator(va.wheel, va.gamma, va.X, va.gains, cert, loop)


def virtual_actuator_bank(design: Design, *, wheels: tuple[int, ...] = (0, 1, 2, 3),
                          kinds: tuple[str, ...] = ("lost", "reversed", "partial")) -> dict[tuple[int, str], VirtualActuator]:
    """One certified virtual actuator per wheel and fault class of :data:`VA_KINDS`."""
    unknown = sorted(set(kinds) - set(VA_KINDS))
    if unknown:
        raise ConfigError(f"virtual actuator kinds must be among {', '.join(VA_KINDS)}, got {unknown}")
    return {(w, k): design_virtual_actuator(design, w, VA_KINDS[k]) for w in wheels for k in kinds}
