"""Independent check of a switching LPV state-feedback design, in plain NumPy: from ``X`` and ``K`` alone it rebuilds
``Gamma_i = K_i X`` and evaluates the smallest eigenvalue of ``X``, the largest eigenvalue of every vertex LMI (44)
and (45), and optionally the frozen closed loops on samples of the true parameter set (eigenvalues in the LMI
region, the region's Lyapunov inequality); a design with any margin not negative is refused with
:class:`CertificateError` (what it proves: docs/theory/certificates.md).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import CertificateError, ConfigError
from .lmiregion import LMIRegion
from .system import SwitchingPolytopicSystem

__all__ = ["FrozenSamples", "Certificate", "certify"]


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
