"""Switching quasi-LPV virtual actuators (after Rotondo, Puig, Nejjari and Romera, IEEE Trans. Ind. Electronics,
2015): ``u_f = N (u_c - c) - M(vartheta) x_D`` hides one faulty wheel from the unchanged nominal controller, with
``N`` constant and exact while the other wheels span the body twists and ``M`` designed by the LMIs (44)-(45)
over the fault's gamma interval, stored in the design file by :func:`add_virtual_actuators` and re-checked on every
:meth:`Design.load` (derivation: docs/theory/fault-tolerance.md; certificate: docs/theory/certificates.md).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import CertificateError, ConfigError
from ..lpv.certificate import Certificate, FrozenSamples, certify, check_fields, file_array, verify_claims
from ..lpv.lmiregion import LMIRegion
from ..lpv.synthesis import PolytopicRegion, SwitchingPolytopicSystem, synthesize
from ..robot.errormodel import input_matrix_lpv
from ..robot.model import base_model
from ..robot.params import Coefficients, RobotParams
from ..validate import number
from .design import (
    UNCHECKED,
    Design,
    box_spin,
    bryson_weights,
    frozen_at,
    is_paper_model,
    lyapunov_matrix,
    read_gains,
    register_section_certifier,
    sample_states,
    vertex_system,
)

__all__ = [
    "VirtualActuator",
    "design_virtual_actuator",
    "certify_virtual_actuator",
    "hiding_matrix",
    "body_input_matrix",
    "design_body_matrix",
    "virtual_actuator_bank",
    "VA_KINDS",
    "VA_SECTION",
    "parse_fault_spec",
    "format_fault_spec",
    "add_virtual_actuators",
    "certify_virtual_actuators",
    "stored_virtual_actuators",
    "random_point_check",
    "vertex_loop_check",
    "FAULT_SPEC_HELP",
]

#: Fault classes of a bank: ``lost`` (gamma = 0, also a stuck wheel), ``reversed`` (-1),
#: ``partial`` (gamma in [0.2, 1]).
VA_KINDS = {"lost": (0.0, 0.0), "reversed": (-1.0, -1.0), "partial": (0.2, 1.0)}


def body_input_matrix(co: Coefficients) -> np.ndarray:
    """``B0``: the rows (vx', vy', omega') of ``B(theta)`` (13) at ``theta = 0``, shape (3, 4)."""
    return input_matrix_lpv(np.asarray(0.0), np.asarray(1.0), co)[[1, 3, 5]]


def design_body_matrix(params: RobotParams) -> np.ndarray:
    """``B0`` of a design's robot, in the robot's frame: :func:`body_input_matrix` of the paper's ring, the
    ``Bb`` (3, N) of any other base's :class:`~omnilpv.robot.model.BaseModel`."""
    if is_paper_model(params):
        return body_input_matrix(params.coefficients())
    return base_model(params).Bb


def _body_matrix(B0: Any) -> np.ndarray:
    """``B0`` as a (3, N) float array, or a ConfigError naming it."""
    try:
        out = np.asarray(B0, dtype=float)
    except (TypeError, ValueError):
        out = np.zeros(0)
    if out.ndim != 2 or out.shape[0] != 3 or not 3 <= out.shape[1] <= 8 or not np.all(np.isfinite(out)):
        raise ConfigError(
            "B0 must be the robot-frame input matrix, 3 rows by one column per wheel (3 to 8) of finite numbers "
            f"(design_body_matrix(params)), got {type(B0).__name__} of shape {np.shape(out)}"
        )
    return out


def _gamma_vector(wheel: int, gamma: float, n_wheels: int) -> np.ndarray:
    g = np.ones(n_wheels)
    g[wheel] = gamma
    return g


def hiding_matrix(gamma: np.ndarray, B0: np.ndarray, *, rank_tol: float = 1e-9) -> tuple[np.ndarray, float]:
    """``N = (B0 diag(gamma))^+ B0`` and the hiding residual ``max |B0 - B0 diag(gamma) N|``.

    ``B0`` is the robot-frame input matrix (3, N) (:func:`design_body_matrix`), ``gamma`` the N wheels'
    effectiveness. The residual is zero (to rounding) exactly when ``B0 diag(gamma)`` has rank 3; then
    ``B_f(theta) N = B(theta)`` at every heading.
    """
    B0 = _body_matrix(B0)
    n_wheels = B0.shape[1]
    gamma = np.asarray(gamma, dtype=float)
    if gamma.shape != (n_wheels,) or not np.all(np.isfinite(gamma)) or np.any(np.abs(gamma) > 1.0):
        raise ConfigError(f"gamma must be {n_wheels} effectiveness values in [-1, 1], got {gamma!r}")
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
    gains : (R, V, N, 6)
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

    def hiding(self, gamma: float, B0: np.ndarray) -> tuple[np.ndarray, float]:
        """``N`` and its residual for the wheel's estimated effectiveness ``gamma`` (``B0``: :func:`hiding_matrix`)."""
        B0 = _body_matrix(B0)
        if self.wheel >= B0.shape[1]:
            raise ConfigError(f"B0 has {B0.shape[1]} wheels; this actuator is for wheel {self.wheel}")
        return hiding_matrix(_gamma_vector(self.wheel, gamma, B0.shape[1]), B0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "wheel": self.wheel,
            "gamma": list(self.gamma),
            "X": self.X.tolist(),
            "M": self.gains.tolist(),
            "certificate": self.certificate.to_dict(),
            "loop": self.loop,
        }


def _faulty_system(design: Design, wheel: int, gammas: tuple[float, ...]) -> SwitchingPolytopicSystem:
    nominal = vertex_system(design.params, design.box, design.partition)
    n_wheels = design.params.n_wheels
    regions = []
    for reg in nominal.regions:
        B = np.concatenate([reg.B * _gamma_vector(wheel, g, n_wheels) for g in gammas])
        regions.append(PolytopicRegion(reg.A, B))
    return SwitchingPolytopicSystem(tuple(regions))


def _interval(gamma: float | tuple[float, float]) -> tuple[float, float]:
    lo, hi = (gamma, gamma) if isinstance(gamma, int | float | np.number) else tuple(gamma)
    lo = number("virtual actuator gamma (lower end)", lo, minimum=-1.0, maximum=1.0)
    hi = number("virtual actuator gamma (upper end)", hi, minimum=-1.0, maximum=1.0)
    if lo > hi or (lo < 0.0 < hi):
        raise ConfigError(
            f"virtual actuator gamma interval must be ordered and not contain both signs "
            f"(B_f would pass through a lost wheel inside it), got [{lo:g}, {hi:g}]"
        )
    return lo, hi


def _nominal_samples(design: Design, n_theta: int, n_omega: int) -> FrozenSamples:
    q = sample_states(box_spin(design.params, design.box), n_theta, n_omega)
    return frozen_at(design.params, design.box, design.partition, q)


def design_virtual_actuator(
    design: Design, wheel: int, gamma: float | tuple[float, float] = 0.0, *, margin: float = 1e-6
) -> VirtualActuator:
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
    n_wheels = design.params.n_wheels
    if isinstance(wheel, bool) or not isinstance(wheel, (int, np.integer)) or not 0 <= wheel < n_wheels:
        raise ConfigError(f"wheel must be an integer in 0..{n_wheels - 1}, got {wheel!r}")
    lo, hi = _interval(gamma)
    # an actuator is immutable and its solve takes seconds: equal requests share one (as design() does)
    key = (
        design.spec_sha256,
        hashlib.sha256(design.X.tobytes() + design.gains.tobytes()).hexdigest(),
        int(wheel),
        lo,
        hi,
        float(margin),
    )
    if key not in _VA_CACHE:
        if len(_VA_CACHE) >= 64:
            _VA_CACHE.pop(next(iter(_VA_CACHE)))
        _VA_CACHE[key] = _design_virtual_actuator(design, int(wheel), lo, hi, margin)
    return _VA_CACHE[key]


_VA_CACHE: dict[tuple[Any, ...], VirtualActuator] = {}


def _design_virtual_actuator(design: Design, wheel: int, lo: float, hi: float, margin: float) -> VirtualActuator:
    gammas = (lo,) if lo == hi else (lo, hi)
    system = _faulty_system(design, int(wheel), gammas)
    Q, R = bryson_weights(design.params.u_max, n_inputs=design.params.n_wheels)
    solution = synthesize(
        system,
        LMIRegion.halfplane(design.sigma),
        objective="guaranteed_cost",
        state_weight=Q,
        input_weight=R,
        margin=margin,
    )
    gains = np.array(solution.gains)
    if lo == hi == 0.0:
        gains[:, :, wheel, :] = 0.0
    return certify_virtual_actuator(design, VirtualActuator(int(wheel), (lo, hi), solution.X, gains, UNCHECKED))


def _combined_loop(
    design: Design, va: VirtualActuator, samples: FrozenSamples, g: np.ndarray, N: np.ndarray
) -> tuple[np.ndarray, float]:
    """Eigenvalues of the combined loop at frozen samples, and the largest ``|B - B_f N|`` there.

    ``g`` (S, N): the effectiveness at each sample; ``N`` (N, N) or (S, N, N). The state
    ``(e_c, x_D)`` obeys ``[[A + B K, 0], [-(B - B_f N) K, A + B_f M]]`` (module docstring);
    the full 12 x 12 matrix is formed and its eigenvalues computed, without using its structure.
    """
    K = np.einsum("si,simn->smn", samples.gamma, design.gains[samples.region])
    M = np.einsum("si,simn->smn", samples.gamma, va.gains[samples.region])
    Bf = samples.B * g[:, None, :]
    gap = samples.B - Bf @ N
    top = np.concatenate([samples.A + samples.B @ K, np.zeros_like(samples.A)], axis=2)
    bottom = np.concatenate([-gap @ K, samples.A + Bf @ M], axis=2)
    return np.linalg.eigvals(np.concatenate([top, bottom], axis=1)), float(np.max(np.abs(gap)))


def certify_virtual_actuator(
    design: Design, va: VirtualActuator, *, n_theta: int = 360, n_omega: int = 13, n_gamma: int = 3
) -> VirtualActuator:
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
    B0, n_wheels = design_body_matrix(design.params), design.params.n_wheels
    cert = None
    worst_real, worst_abs, worst_hiding = -np.inf, 0.0, 0.0
    base = _nominal_samples(design, n_theta, n_omega)
    for g in np.linspace(lo, hi, n_gamma if hi > lo else 1):
        g_vec = _gamma_vector(va.wheel, float(g), n_wheels)
        samples = FrozenSamples(region=base.region, gamma=base.gamma, A=base.A, B=base.B * g_vec)
        c = certify(system, region, va.X, list(va.gains), samples=samples, raise_on_failure=False)
        if cert is None or not c.passed or c.max_sampled_pole_margin > cert.max_sampled_pole_margin:
            cert = c
        N, residual = hiding_matrix(g_vec, B0)
        eig, hidden = _combined_loop(design, va, base, np.broadcast_to(g_vec, (len(base.region), n_wheels)), N)
        worst_hiding = max(worst_hiding, residual, hidden)
        worst_real = max(worst_real, float(np.max(eig.real)))
        worst_abs = max(worst_abs, float(np.max(np.abs(eig))))
    assert cert is not None
    loop = {
        "max_real_part": worst_real,
        "required_real_part": -design.sigma,
        "max_abs_eig": worst_abs,
        "max_hiding_residual": worst_hiding,
        "n_samples": int(cert.n_samples) * (n_gamma if hi > lo else 1),
        "passed": bool(worst_real < -design.sigma and worst_hiding < 1e-9 and cert.passed),
    }
    if not loop["passed"]:
        raise CertificateError(
            f"virtual actuator for wheel {va.wheel}, gamma in [{lo:g}, {hi:g}] refused: combined-loop max real part "
            f"{worst_real:.4g} (must be < {-design.sigma:g}), hiding residual {worst_hiding:.3g} (must be ~0), "
            f"LMI certificate {'passed' if cert.passed else 'failed'}; do not use it"
        )
    return VirtualActuator(va.wheel, va.gamma, va.X, va.gains, cert, loop)


def check_redundancy(params: RobotParams, wheel: int) -> None:
    """Refuse, with what can still be done, to hide the loss of ``wheel`` on a base whose other wheels do not
    span every body twist (a three-wheel omni base): no virtual actuator can give back a direction no wheel
    drives."""
    missing = params.wheels.twist_lost_without(wheel)
    if missing is not None:
        raise ConfigError(
            f"wheel {wheel}: once it is lost, the other {params.n_wheels - 1} wheels cannot drive the body twist "
            f"(vx, vy, omega) ~ ({missing[0]:.3g}, {missing[1]:.3g}, {missing[2]:.3g}), so no virtual actuator can "
            "hide the loss on this base; what can still be done: detect and isolate it (`omnilpv.fault.detect`, "
            "on this base's own model), design and certify virtual actuators for a weakened or reversed wheel "
            "(`--faults partial@J,reversed@J`) for the fault-tolerant loop, and stop the robot safely on a loss "
            "(command 0 V: `FTC(stop=True)` in the loop)"
        )


def virtual_actuator_bank(
    design: Design,
    *,
    wheels: tuple[int, ...] | None = None,
    kinds: tuple[str, ...] = ("lost", "reversed", "partial"),
) -> dict[tuple[int, str], VirtualActuator]:
    """One certified virtual actuator per wheel (every wheel of the design's robot by default) and fault class of
    :data:`VA_KINDS`.

    The design file's ``virtual_actuators`` section (:func:`add_virtual_actuators`), where it
    has the pair, supplies it (certified on load, no LMI solver needed); the others are designed.
    """
    unknown = sorted(set(kinds) - set(VA_KINDS))
    if unknown:
        raise ConfigError(f"virtual actuator kinds must be among {', '.join(VA_KINDS)}, got {unknown}")
    wheels = tuple(range(design.params.n_wheels)) if wheels is None else wheels
    if "lost" in kinds:  # a weakened or reversed wheel still pushes: only its loss can take a direction away
        for w in wheels:
            check_redundancy(design.params, w)
    stored = stored_virtual_actuators(design)
    return {
        (w, k): stored[(w, k)] if (w, k) in stored else design_virtual_actuator(design, w, VA_KINDS[k])
        for w in wheels
        for k in kinds
    }


# ---------------------------------------------------------------------------------------------
# The ``virtual_actuators`` section of a design file (``omnilpv design --faults SPEC``)
# ---------------------------------------------------------------------------------------------

#: Name of the design file section that holds a bank of virtual actuators.
VA_SECTION = "virtual_actuators"
#: The meaning of the stored ``M`` and ``X``, as the section states it (a file stating another is refused).
VA_CONVENTION = (
    "u_f = N (u_c - c) - M(vartheta) x_D, x_D' = (A + B_f M) x_D + (B - B_f N) u_c, the nominal "
    "controller sees e - x_D; N = (B0 diag gamma)^+ B0; M of a region in itertools.product order "
    "over (th1, th2, th3) in {lo, hi}^3, like K"
)
#: Random points of the true parameter set (and of the gamma interval) checked per actuator, on
#: top of the vertex LMIs and the frozen grid of :func:`certify_virtual_actuator`.
N_RANDOM_POINTS = 2000
#: What ``--faults`` accepts (one line of help, the same words as the refusals).
FAULT_SPEC_HELP = (
    "KIND[@WHEELS],...: KIND one of lost, reversed, partial (gamma in [0.2, 1]) or all; WHEELS 'all' "
    "(the default) or wheel indices (0..3 on the paper's robot) separated by commas, e.g. 'lost@all,reversed@1,3'"
)
_SYNTAX = "KIND[@WHEELS],..., e.g. 'lost@all,reversed@1,3'"


def _is_wheel(text: str, n_wheels: int) -> bool:
    return text in {str(j) for j in range(n_wheels)}


def parse_fault_spec(spec: str, *, what: str = "faults", n_wheels: int = 4) -> tuple[tuple[int, str], ...]:
    """The ``(wheel, kind)`` pairs of a fault specification, in canonical order.

    ``spec`` is a comma-separated list of ``KIND[@WHEELS]``: ``KIND`` one of
    :data:`VA_KINDS` (``lost``, ``reversed``, ``partial``) or ``all`` (the three of them);
    ``WHEELS`` is ``all`` (the default) or wheel indices ``0 .. n_wheels - 1``; a bare index after a comma
    continues the previous item's list (``lost@all,reversed@1,3`` is ``lost`` on every wheel
    and ``reversed`` on wheels 1 and 3). A stuck wheel is hidden by its ``lost`` actuator
    (the FTC loop's class for it).

    Raises
    ------
    ConfigError
        Naming ``what``, the item and the allowed values.
    """
    if isinstance(n_wheels, bool) or not isinstance(n_wheels, (int, np.integer)) or not 3 <= n_wheels <= 8:
        raise ConfigError(f"n_wheels must be the robot's number of wheels, an integer in 3..8, got {n_wheels!r}")
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"{what} must be a text {FAULT_SPEC_HELP}, got {spec!r}")
    items: list[tuple[str, list[str]]] = []
    for token in (t.strip() for t in spec.split(",")):
        if _is_wheel(token, n_wheels) and items and items[-1][1] != ["all"]:
            items[-1][1].append(token)  # a bare index continues the previous item's wheel list
            continue
        kind, at, wheel = (part.strip() for part in token.partition("@"))
        items.append((kind, [wheel] if at else ["all"]))
    pairs: set[tuple[int, str]] = set()
    for kind, wheels in items:
        if kind != "all" and kind not in VA_KINDS:
            raise ConfigError(
                f"{what}: kind {kind!r} must be one of {', '.join(VA_KINDS)} or all ({_SYNTAX}), got {spec!r}"
            )
        if wheels == ["all"]:
            chosen = list(range(n_wheels))
        elif all(_is_wheel(w, n_wheels) for w in wheels):
            chosen = [int(w) for w in wheels]
        else:
            bad = next(w for w in wheels if not _is_wheel(w, n_wheels))
            raise ConfigError(
                f"{what}: wheel {bad!r} of {kind!r} must be 'all' or an index 0..{n_wheels - 1} ({_SYNTAX}), "
                f"got {spec!r}"
            )
        for k in tuple(VA_KINDS) if kind == "all" else (kind,):
            pairs.update((j, k) for j in chosen)
    return tuple(sorted(pairs, key=lambda p: (p[0], tuple(VA_KINDS).index(p[1]))))


def format_fault_spec(pairs: Any) -> str:
    """The canonical text of ``(wheel, kind)`` pairs (:func:`parse_fault_spec` reads it back)."""
    by_kind = {k: sorted(w for w, kind in pairs if kind == k) for k in VA_KINDS}
    return ",".join(f"{k}@{','.join(map(str, wheels))}" for k, wheels in by_kind.items() if wheels)


def _fault_pairs(faults: Any, n_wheels: int) -> tuple[tuple[int, str], ...]:
    if isinstance(faults, str):
        return parse_fault_spec(faults, what="faults", n_wheels=n_wheels)
    try:
        pairs = [(w, k) for w, k in faults]
    except (TypeError, ValueError):
        raise ConfigError(f"faults must be a text {FAULT_SPEC_HELP}, or (wheel, kind) pairs, got {faults!r}") from None
    # the same checks and order as the text form
    return parse_fault_spec(",".join(f"{k}@{w}" for w, k in pairs), what="faults", n_wheels=n_wheels) if pairs else ()


def _section_digest(info: dict[str, Any]) -> str:
    """SHA-256 of what a section's certificate was computed from (its faults and actuators)."""
    return hashlib.sha256(
        json.dumps({"faults": info["faults"], "actuators": info["actuators"]}, sort_keys=True).encode()
    ).hexdigest()


def _read_actuators(design: Design, info: dict[str, Any]) -> dict[tuple[int, str], VirtualActuator]:
    """The section's actuators from their numbers alone (no certificate yet); refuses what cannot be one.

    Every ``(wheel, kind)`` of the section's ``faults`` must have exactly one actuator and no
    other may be there; its ``gamma`` must be the interval of its class (:data:`VA_KINDS`,
    the one the FTC loop switches to); a lost wheel's row of ``M`` must be zero (it gets no
    command: the certificate of ``A + B_f M`` cannot see that row, since ``B_f``'s column is zero).
    """
    check_fields(
        VA_SECTION, info, {"faults", "convention", "actuators", "certificate"}, required=("faults", "actuators")
    )
    if "convention" in info:  # the meaning of M: a file stating another is not the file this code reads
        verify_claims(f"{VA_SECTION}.convention", info["convention"], VA_CONVENTION)
    n_wheels = design.params.n_wheels
    declared = parse_fault_spec(info["faults"], what=f"{VA_SECTION} section: faults", n_wheels=n_wheels)
    entries = info["actuators"]
    if not isinstance(entries, list) or len(entries) > len(VA_KINDS) * n_wheels:
        raise ConfigError(
            f"{VA_SECTION} section: actuators must be a list of at most {len(VA_KINDS) * n_wheels} (one per wheel and "
            f"fault class), got {len(entries) if isinstance(entries, list) else type(entries).__name__}"
        )
    found: dict[tuple[int, str], VirtualActuator] = {}
    for i, entry in enumerate(entries):
        where = f"{VA_SECTION} section: actuator {i}"
        check_fields(
            f"{VA_SECTION}.actuators[{i}]",
            entry,
            {"wheel", "kind", "gamma", "X", "M"},
            required=("wheel", "kind", "gamma", "X", "M"),
        )
        wheel, kind = entry["wheel"], entry["kind"]
        if isinstance(wheel, bool) or not isinstance(wheel, int) or not 0 <= wheel < n_wheels or kind not in VA_KINDS:
            raise ConfigError(
                f"{where}: wheel must be 0..{n_wheels - 1} and kind one of {', '.join(VA_KINDS)}, got {wheel!r} and "
                f"{kind!r}"
            )
        if (wheel, kind) in found:
            raise CertificateError(
                f"{where}: a second actuator for wheel {wheel}, {kind}: refused (which one "
                "would the loop use?); redesign with `omnilpv design --faults`"
            )
        gamma = tuple(file_array(f"{VA_SECTION}.actuators[{i}].gamma", entry["gamma"], shape=(2,)).tolist())
        if gamma != VA_KINDS[kind]:
            raise CertificateError(
                f"{where}: gamma {list(gamma)} is not the interval {list(VA_KINDS[kind])} of "
                f"class {kind!r} that the fault-tolerant loop switches to: refused; redesign "
                "with `omnilpv design --faults`"
            )
        X = lyapunov_matrix(f"{VA_SECTION}.actuators[{i}].X", entry["X"])
        M = read_gains(
            f"{VA_SECTION}.actuators[{i}].M", entry["M"], shape=design.gains.shape, u_max=design.params.u_max
        )
        if kind == "lost" and np.any(M[:, :, wheel, :] != 0.0):
            raise CertificateError(
                f"{where}: the lost wheel {wheel} has a nonzero row of M (it must get no command): refused"
            )
        found[(wheel, kind)] = VirtualActuator(wheel, gamma, X, M, certificate=UNCHECKED)
    missing, unlisted = sorted(set(declared) - set(found)), sorted(set(found) - set(declared))
    if missing or unlisted:
        raise CertificateError(
            f"{VA_SECTION} section: its faults {info['faults']!r} and its actuators disagree (no actuator for "
            f"{format_fault_spec(missing) or '-'}; not listed: {format_fault_spec(unlisted) or '-'}): refused; "
            "redesign with `omnilpv design --faults`"
        )
    return found


def random_point_check(
    design: Design, va: VirtualActuator, *, n: int = N_RANDOM_POINTS, seed: int = 0
) -> dict[str, Any]:
    """The combined loop at ``n`` random points of the true parameter set and of the gamma interval.

    Heading uniform on [0, 2 pi), angular speed uniform within the design's box, gamma
    uniform in the actuator's interval; ``N`` from the pseudo-inverse at each point. Between
    the grid points of :func:`certify_virtual_actuator` nothing else would look.

    Raises
    ------
    CertificateError
        When a frozen combined loop has a pole at ``Re z >= -sigma`` or the hiding is not exact.
    """
    rng = np.random.default_rng(seed)
    w = box_spin(design.params, design.box)
    q = np.zeros((n, 6))
    q[:, 4], q[:, 5] = rng.uniform(0.0, 2.0 * np.pi, n), rng.uniform(-w, w, n)
    samples = frozen_at(design.params, design.box, design.partition, q)
    g = np.ones((n, design.params.n_wheels))
    g[:, va.wheel] = rng.uniform(va.gamma[0], va.gamma[1], n)
    B0 = design_body_matrix(design.params)
    N = np.linalg.pinv(B0 * g[:, None, :], rcond=1e-9) @ B0
    eig, residual = _combined_loop(design, va, samples, g, N)
    worst = float(np.max(eig.real))
    result = {
        "n_points": n,
        "seed": seed,
        "max_real_part": worst,
        "max_hiding_residual": residual,
        "passed": bool(worst < -design.sigma and residual < 1e-9),
    }
    if not result["passed"]:
        raise CertificateError(
            f"virtual actuator for wheel {va.wheel}, gamma in [{va.gamma[0]:g}, {va.gamma[1]:g}] refused at random "
            f"points: combined-loop max real part {worst:.4g} (must be < {-design.sigma:g}), hiding residual "
            f"{residual:.3g} (must be ~0); do not use it"
        )
    return result


def vertex_loop_check(design: Design, va: VirtualActuator) -> dict[str, Any]:
    """The combined loop at every vertex pair ``(A_i, B_w)`` of every region and both ends of gamma.

    The vertex LMIs imply these poles lie in ``Re z < -sigma``; computing them (12 x 12, with the
    nominal ``K_i`` and the actuator's ``M_i``) checks the stored numbers without any LMI.

    Raises
    ------
    CertificateError
        When a vertex loop has a pole at ``Re z >= -sigma``.
    """
    nominal = vertex_system(design.params, design.box, design.partition)
    B0, n_wheels = design_body_matrix(design.params), design.params.n_wheels
    worst, count = -np.inf, 0
    for r, reg in enumerate(nominal.regions):
        n_a, n_b = reg.A.shape[0], reg.B.shape[0]
        pairs = FrozenSamples(
            region=np.full(n_a * n_b, r),
            gamma=np.repeat(np.eye(n_a), n_b, axis=0),
            A=np.repeat(reg.A, n_b, axis=0),
            B=np.tile(reg.B, (n_a, 1, 1)),
        )
        for g in sorted(set(va.gamma)):
            g_vec = _gamma_vector(va.wheel, g, n_wheels)
            eig, _ = _combined_loop(
                design, va, pairs, np.broadcast_to(g_vec, (n_a * n_b, n_wheels)), hiding_matrix(g_vec, B0)[0]
            )
            worst, count = max(worst, float(np.max(eig.real))), count + n_a * n_b
    result = {"n_vertex_pairs": count, "max_real_part": worst, "passed": bool(worst < -design.sigma)}
    if not result["passed"]:
        raise CertificateError(
            f"virtual actuator for wheel {va.wheel}, gamma in [{va.gamma[0]:g}, {va.gamma[1]:g}] refused at the "
            f"polytope's vertices: combined-loop max real part {worst:.4g} (must be < {-design.sigma:g})"
        )
    return result


def certify_virtual_actuators(design: Design) -> dict[str, Any]:
    """Re-check a design's ``virtual_actuators`` section from its numbers alone (NumPy, no solver).

    Per actuator: the structure (:func:`_read_actuators`), then :func:`certify_virtual_actuator`
    (``X > 0``, vertex LMIs of ``A + B_f M``, frozen grid, combined loop over the gamma
    interval, hiding residual), :func:`vertex_loop_check` and :func:`random_point_check`. Registered with
    :meth:`Design.load` (:func:`~omnilpv.control.design.register_section_certifier`).

    Raises
    ------
    CertificateError
        When any actuator fails, or the section's faults and actuators disagree.
    """
    info = design.extra[VA_SECTION]
    per: list[dict[str, Any]] = []
    for seed, ((wheel, kind), va) in enumerate(_read_actuators(design, info).items()):
        checked = certify_virtual_actuator(design, va)
        per.append(
            {
                "wheel": wheel,
                "kind": kind,
                "gamma": list(va.gamma),
                "certificate": checked.certificate.to_dict(),
                "loop": checked.loop,
                "vertices": vertex_loop_check(design, checked),
                "random_points": random_point_check(design, va, seed=seed),
            }
        )
    worst = max([max(a["loop"]["max_real_part"], a["random_points"]["max_real_part"]) for a in per], default=-np.inf)
    return {
        "passed": True,
        "faults": info["faults"],
        "n_actuators": len(per),
        "max_real_part": worst,
        "vertex_max_real_part": max([a["vertices"]["max_real_part"] for a in per], default=-np.inf),
        "required_real_part": -design.sigma,
        "max_hiding_residual": max([a["loop"]["max_hiding_residual"] for a in per], default=0.0),
        "digest": _section_digest(info),
        "actuators": per,
    }


register_section_certifier(VA_SECTION, certify_virtual_actuators)


def stored_virtual_actuators(design: Design) -> dict[tuple[int, str], VirtualActuator]:
    """The certified virtual actuators of a design's ``virtual_actuators`` section (``{}`` without one).

    The section's certificate is the one computed on load (or by :func:`add_virtual_actuators`);
    when the numbers no longer match what it was computed from, they are certified again.
    """
    if not isinstance(design, Design):
        raise ConfigError(f"design must be an omnilpv Design, got {type(design).__name__}")
    info = design.extra.get(VA_SECTION)
    if info is None:
        return {}
    cert = info.get("certificate")
    if not isinstance(cert, dict) or not cert.get("passed") or cert.get("digest") != _section_digest(info):
        cert = info["certificate"] = certify_virtual_actuators(design)
    checked = {(a["wheel"], a["kind"]): a for a in cert["actuators"]}
    out = {}
    for key, va in _read_actuators(design, info).items():
        c = {k: v for k, v in checked[key]["certificate"].items() if k != "passed"}
        out[key] = VirtualActuator(va.wheel, va.gamma, va.X, va.gains, Certificate(**c), dict(checked[key]["loop"]))
    return out


def add_virtual_actuators(design: Design, *, faults: Any, margin: float = 1e-6) -> Design:
    """``design`` with certified virtual actuators for ``faults`` in its ``virtual_actuators`` section.

    Parameters
    ----------
    faults
        A fault specification (:func:`parse_fault_spec`, e.g. ``"lost@all,reversed@1,3"``)
        or ``(wheel, kind)`` pairs. Actuators the design already holds are kept (not redesigned).
    margin
        Passed to :func:`design_virtual_actuator`.

    Returns
    -------
    Design
        A new design; :meth:`Design.save` writes the section, :meth:`Design.load` certifies it
        again, and :func:`virtual_actuator_bank` takes its actuators instead of designing them.

    Raises
    ------
    ConfigError, InfeasibleDesignError, CertificateError
    """
    pairs = _fault_pairs(faults, design.params.n_wheels)
    if not pairs:
        raise ConfigError(f"faults must name at least one fault ({FAULT_SPEC_HELP})")
    for wheel in sorted({w for w, k in pairs if k == "lost"}):  # only a loss can take a direction away
        check_redundancy(design.params, wheel)
    bank = stored_virtual_actuators(design)
    for wheel, kind in pairs:
        if (wheel, kind) not in bank:
            bank[(wheel, kind)] = design_virtual_actuator(design, wheel, VA_KINDS[kind], margin=margin)
    keys = parse_fault_spec(format_fault_spec(bank), what="faults", n_wheels=design.params.n_wheels)  # canonical order
    section: dict[str, Any] = {
        "faults": format_fault_spec(keys),
        "convention": VA_CONVENTION,
        "actuators": [
            {
                "wheel": w,
                "kind": k,
                "gamma": list(VA_KINDS[k]),
                "X": bank[(w, k)].X.tolist(),
                "M": bank[(w, k)].gains.tolist(),
            }
            for w, k in keys
        ],
    }
    extended = replace(design, extra={**design.extra, VA_SECTION: section})
    section["certificate"] = certify_virtual_actuators(extended)
    return extended
