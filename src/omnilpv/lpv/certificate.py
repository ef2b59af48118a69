"""Independent check of a switching LPV state-feedback design, in plain NumPy: from ``X`` and ``K`` alone it rebuilds
``Gamma_i = K_i X`` and evaluates the smallest eigenvalue of ``X``, the largest eigenvalue of every vertex LMI (44)
and (45), and optionally the frozen closed loops on samples of the true parameter set (eigenvalues in the LMI
region, the region's Lyapunov inequality); a design with any margin not negative is refused with
:class:`CertificateError` (what it proves: docs/theory/certificates.md).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..errors import CertificateError, ConfigError, DesignFileError
from .lmiregion import LMIRegion
from .system import SwitchingPolytopicSystem

__all__ = [
    "FrozenSamples",
    "Certificate",
    "certify",
    "MAGNITUDE_BOUND",
    "MAX_DEPTH",
    "CLAIM_RTOL",
    "check_file_numbers",
    "file_array",
    "check_fields",
    "verify_claims",
]


@dataclass(frozen=True, eq=False)
class FrozenSamples:
    """Points of the true parameter set: region index, gain coordinates and the plant there.

    Shapes: ``region (S,)``, ``gamma (S, N)``, ``A (S, n, n)``, ``B (S, n, m)``.
    """

    region: np.ndarray
    gamma: np.ndarray
    A: np.ndarray
    B: np.ndarray


@dataclass(frozen=True)
class Certificate:
    """Margins of a design; every ``max_*`` must be negative and ``min_eig_X`` positive."""

    min_eig_X: float
    max_eig_stability_lmi: float
    max_eig_region_lmi: float
    n_vertex_lmis: int
    n_samples: int
    max_sampled_pole_margin: float
    max_sampled_real_part: float
    max_sampled_lyapunov: float
    max_sampled_abs_eig: float = float("nan")
    """Largest ``|lambda|`` of the sampled frozen closed loops [rad/s]: how fast the loop is."""

    @property
    def passed(self) -> bool:
        worst = [self.max_eig_stability_lmi, self.max_eig_region_lmi]
        if self.n_samples:
            worst += [self.max_sampled_pole_margin, self.max_sampled_lyapunov]
        return bool(self.min_eig_X > 0.0 and all(np.isfinite(worst)) and max(worst) < 0.0)

    def to_dict(self) -> dict[str, float | int | bool]:
        out: dict[str, float | int | bool] = asdict(self)
        out["passed"] = self.passed
        return out


def _workers() -> int:
    return max(1, min(8, os.cpu_count() or 1))


def _chunks_of(samples: FrozenSamples) -> int:
    """Chunks per region: about 2,000 samples each, at least one per worker."""
    return max(_workers(), len(samples.region) // 2000 // max(1, len(np.unique(samples.region))))


def _sampled_margins(
    samples: FrozenSamples, idx: np.ndarray, K: np.ndarray, X: np.ndarray, region: LMIRegion
) -> tuple[float, float, float, float]:
    """Largest real part, largest ``|lambda|``, pole margin and Lyapunov margin over the samples ``idx``."""
    K_sched = np.einsum("si,imn->smn", samples.gamma[idx], K)
    closed = samples.A[idx] + samples.B[idx] @ K_sched
    eig = np.linalg.eigvals(closed)
    M = closed @ X
    return (
        float(np.max(eig.real)),
        float(np.max(np.abs(eig))),
        float(np.max(region.margins(eig))),
        float(np.max(np.linalg.eigvalsh(region.block_stack(X, M)))),
    )


def certify(
    system: SwitchingPolytopicSystem,
    region: LMIRegion,
    X: np.ndarray,
    gains: Sequence[np.ndarray],
    *,
    samples: FrozenSamples | None = None,
    raise_on_failure: bool = True,
) -> Certificate:
    """Check ``(X, K)`` against the vertex LMIs and, if given, frozen samples of the true system.

    Raises
    ------
    CertificateError
        When a margin has the wrong sign (unless ``raise_on_failure=False``).
    """
    X = np.asarray(X, dtype=float)
    n, m = system.n_states, system.n_inputs
    if X.shape != (n, n) or len(gains) != len(system.regions):
        raise ConfigError(f"certify: X must be {n}x{n} and there must be one gain set per region")
    if not np.all(np.isfinite(X)):
        raise CertificateError("certify: X has non-finite entries")
    X = 0.5 * (X + X.T)
    min_eig_X = float(np.linalg.eigvalsh(X)[0])
    stab, reg_lmi = -np.inf, -np.inf
    count = 0
    for reg, K in zip(system.regions, gains, strict=False):
        K = np.asarray(K, dtype=float)
        if K.shape != (reg.A.shape[0], m, n):
            raise ConfigError(f"certify: gains of a region must have shape {(reg.A.shape[0], m, n)}, got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise CertificateError("certify: a gain has non-finite entries")
        # M[i, w] = A_i X + B_w K_i X for every vertex pair, vectorised.
        closed = reg.A[:, None] + np.einsum("wnm,imk->iwnk", reg.B, K)
        M = closed @ X
        stab = max(stab, float(np.max(np.linalg.eigvalsh(M + np.swapaxes(M, -1, -2)))))
        blocks = region.block_stack(X, M.reshape(-1, n, n))
        reg_lmi = max(reg_lmi, float(np.max(np.linalg.eigvalsh(blocks))))
        count += M.shape[0] * M.shape[1]

    pole, real, lyap, fastest, n_samples = -np.inf, -np.inf, -np.inf, 0.0, 0
    if samples is not None:
        n_samples = int(len(samples.region))
        chunks = [
            (idx, np.asarray(K, dtype=float))
            for r, K in enumerate(gains)
            for idx in np.array_split(np.flatnonzero(samples.region == r), _chunks_of(samples))
            if idx.size
        ]
        # LAPACK releases the GIL: the chunks' eigenvalue problems run on every core
        with ThreadPoolExecutor(max_workers=_workers()) as pool:
            results = list(pool.map(lambda chunk: _sampled_margins(samples, chunk[0], chunk[1], X, region), chunks))
        for c_real, c_fastest, c_pole, c_lyap in results:
            real, fastest, pole, lyap = max(real, c_real), max(fastest, c_fastest), max(pole, c_pole), max(lyap, c_lyap)

    cert = Certificate(
        min_eig_X=min_eig_X,
        max_eig_stability_lmi=stab,
        max_eig_region_lmi=reg_lmi,
        n_vertex_lmis=count,
        n_samples=n_samples,
        max_sampled_pole_margin=pole if n_samples else float("nan"),
        max_sampled_real_part=real if n_samples else float("nan"),
        max_sampled_lyapunov=lyap if n_samples else float("nan"),
        max_sampled_abs_eig=fastest if n_samples else float("nan"),
    )
    if raise_on_failure and not cert.passed:
        raise CertificateError(
            "design refused: its certificate failed "
            f"(min eig X = {cert.min_eig_X:.3g}, max eig (44) = {cert.max_eig_stability_lmi:.3g}, "
            f"max eig (45) = {cert.max_eig_region_lmi:.3g}, sampled pole margin = {cert.max_sampled_pole_margin:.3g}, "
            f"sampled Lyapunov = {cert.max_sampled_lyapunov:.3g}; all must be negative, min eig X positive). "
            "Do not use these gains; redesign."
        )
    return cert


# -- numbers read from an untrusted file, and the claims stored beside them ---------------------------

#: Largest magnitude of any number in a file whose claims are re-derived (a design file), unless its
#: field has a narrower range. No quantity of the robot's problem comes near: the largest are Lyapunov
#: matrices and slacks (squared semi-axes of ``e^T X^-1 e <= 1`` in SI units, at most about 2.5e5 in the
#: designs ``omnilpv.design`` makes; 1e12 would be a semi-axis of 1000 km). It keeps every product the
#: checks form (``K X K^T``: ``1e10 * 1e12 * 1e10``) far below float64's overflow at 1.8e308, so a file
#: is refused as bad input before any arithmetic could overflow.
MAGNITUDE_BOUND = 1e12
#: Deepest nesting of lists and tables in such a file (the design format uses 6: ``actuators[i].M[r][v][j]``).
MAX_DEPTH = 16
#: Relative tolerance of a stored claim against its recomputation. A file written by this version holds
#: exactly what the recomputation gives (the same functions of the same numbers, so rounding alone:
#: about 1e-15). Files written before held the solver's attraction level and box scale, which the
#: recomputation from ``X`` and the gains matches to the interior-point solver's precision (Clarabel's
#: default relative gap and feasibility tolerances are 1e-8; measured 3e-10 and 3e-9 on the robust and
#: saturation designs). 1e-6 leaves a factor 100 above that, and is 1000 times below the last digit the
#: promise's words print (3 or 4 significant digits): no edit that shows can pass.
CLAIM_RTOL = 1e-6


def check_file_numbers(doc: Any, *, error: type[Exception] = DesignFileError) -> None:
    """Refuse (``error``) any number of ``doc`` that is not finite or is above :data:`MAGNITUDE_BOUND`,
    and nesting deeper than :data:`MAX_DEPTH`, naming the field (``regions[2].K[0][1][3]``)."""
    stack: list[tuple[Any, str, int]] = [(doc, "", 0)]
    while stack:
        value, where, depth = stack.pop()
        if isinstance(value, dict):
            if depth >= MAX_DEPTH:
                raise error(
                    f"{where or 'the file'} is nested deeper than {MAX_DEPTH} levels (no field of the format is)"
                )
            stack.extend((v, f"{where}.{k}" if where else str(k), depth + 1) for k, v in value.items())
        elif isinstance(value, list):
            if depth >= MAX_DEPTH:
                raise error(
                    f"{where or 'the file'} is nested deeper than {MAX_DEPTH} levels (no field of the format is)"
                )
            stack.extend((v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            try:
                ok = math.isfinite(value) and abs(value) <= MAGNITUDE_BOUND
            except OverflowError:  # an integer of hundreds of digits
                ok = False
            if not ok:
                shown = repr(value) if len(repr(value)) <= 24 else f"{repr(value)[:12]}... ({len(repr(value))} digits)"
                raise error(
                    f"{where} = {shown} is out of range: every number of the file must be finite and within "
                    f"+-{MAGNITUDE_BOUND:g} (fields with a narrower range say so)"
                )
        elif not (value is None or isinstance(value, (str, bool))):
            raise error(f"{where} holds a {type(value).__name__}, which is not a JSON value")


def file_array(
    where: str,
    value: Any,
    *,
    shape: tuple[int, ...] | None = None,
    bound: float = MAGNITUDE_BOUND,
    unit: str = "",
    why: str = "",
    minimum: float | None = None,
) -> np.ndarray:
    """``value`` (nested lists of JSON numbers) as a float array, or :class:`DesignFileError` naming ``where``,
    the shape and the allowed range. No strings, booleans or nulls; every entry finite, ``|v| <= bound``
    (and ``>= minimum`` when given)."""

    def leaves(v: Any) -> bool:
        if isinstance(v, list):
            return all(leaves(x) for x in v)
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    span = f"[{minimum:g}, {bound:g}]" if minimum is not None else f"+-{bound:g}"
    described = f"finite numbers within {span}{' ' + unit if unit else ''}{' (' + why + ')' if why else ''}"
    if not leaves(value):
        raise DesignFileError(f"{where} must hold {described} only, got {_excerpt(value)}")
    try:
        arr = np.array(value, dtype=float)
    except (ValueError, OverflowError):
        raise DesignFileError(f"{where} must be a regular array of {described}, got {_excerpt(value)}") from None
    if shape is not None and arr.shape != shape:
        raise DesignFileError(f"{where} must have shape {shape}, got {arr.shape}")
    bad = ~np.isfinite(arr) | (np.abs(arr) > bound) | (arr < minimum if minimum is not None else False)
    if np.any(bad):
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise DesignFileError(
            f"{where}{''.join(f'[{i}]' for i in index)} = {arr[index]!r} is out of range: it must hold {described}"
        )
    return arr


def check_fields(where: str, table: Any, allowed: Any, *, required: Any = ()) -> dict[str, Any]:
    """``table`` as a dict whose keys are all in ``allowed`` and include ``required``, or
    :class:`DesignFileError` naming the unknown or missing ones: a field the reader does not re-derive
    or use cannot stand in the file as a claim."""
    if not isinstance(table, dict):
        raise DesignFileError(f"{where} must be a table, got {type(table).__name__}")
    unknown = sorted(str(k) for k in table if k not in allowed)
    if unknown:
        raise DesignFileError(
            f"{where} has unknown field(s) {', '.join(map(repr, unknown))} (not a number omnilpv re-derives or "
            f"uses); allowed: {', '.join(sorted(allowed))}"
        )
    missing = [k for k in required if k not in table]
    if missing:
        raise DesignFileError(f"{where} lacks the field(s) {', '.join(map(repr, missing))}")
    return table


def verify_claims(
    where: str, stored: Any, fresh: Any, *, rtol: float = CLAIM_RTOL, basis: str = "the design's own numbers give"
) -> None:
    """Refuse (:class:`CertificateError`) a stored claim that is not its recomputation ``fresh``: numbers to
    ``rtol`` (:data:`CLAIM_RTOL`), texts, booleans and keys exactly. A key of ``fresh`` missing from
    ``stored`` is not a claim (the recomputation fills it); a key of ``stored`` missing from ``fresh`` is
    refused (nothing re-derives it). ``basis`` says what ``fresh`` was recomputed from."""
    found = _mismatch(stored, fresh, where, rtol)
    if found is not None:
        path, said, recomputed = found
        raise CertificateError(
            f"{path} is {said}, but {basis} {recomputed} (recomputed on load): the file "
            "was edited; redesign with `omnilpv design` instead of editing a design file"
        )


def _excerpt(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}..."


def _mismatch(stored: Any, fresh: Any, where: str, rtol: float) -> tuple[str, str, str] | None:
    if isinstance(fresh, np.ndarray):
        fresh = fresh.tolist()
    if isinstance(fresh, dict):
        if not isinstance(stored, dict):
            return where, _excerpt(stored), "a table"
        for key, value in stored.items():
            if key not in fresh:
                return (
                    f"{where}.{key}",
                    _excerpt(value),
                    "no such field (it is not re-derived, so it cannot be a claim)",
                )
            found = _mismatch(value, fresh[key], f"{where}.{key}", rtol)
            if found is not None:
                return found
        return None
    if isinstance(fresh, (list, tuple)):
        if not isinstance(stored, list) or len(stored) != len(fresh):
            return where, _excerpt(stored), f"{len(fresh)} entries"
        for i, (s, f) in enumerate(zip(stored, fresh, strict=True)):
            found = _mismatch(s, f, f"{where}[{i}]", rtol)
            if found is not None:
                return found
        return None
    if isinstance(fresh, np.bool_):
        fresh = bool(fresh)
    if isinstance(fresh, (bool, str)) or fresh is None:
        return None if type(stored) is type(fresh) and stored == fresh else (where, _excerpt(stored), _excerpt(fresh))
    number_ok = isinstance(stored, (int, float)) and not isinstance(stored, bool)
    if number_ok and (stored == fresh or math.isclose(stored, float(fresh), rel_tol=rtol, abs_tol=0.0)):
        return None
    return where, _excerpt(stored), f"{float(fresh):.9g}"
