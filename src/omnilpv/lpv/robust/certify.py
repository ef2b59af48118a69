"""The independent check of a robust design, in NumPy from its numbers alone: :func:`certify_robust`
evaluates every vertex ``(i, w, u)`` of scheduling x uncertainty for the design's Lyapunov condition and
returns the margins as a :class:`RobustCertificate` (what each condition proves: ``docs/theory/lyapunov.md``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ...errors import CertificateError, ConfigError
from ..lmiregion import LMIRegion
from .conditions import LYAPUNOV_CONDITIONS, halfplane_sigma
from .switched import dwell_time, jump_bound, region_pairs
from .uncertain import UncertainSwitchingSystem, vertex_closed_loops

__all__ = ["RobustCertificate", "certify_robust"]


@dataclass(frozen=True)
class RobustCertificate:
    """Margins of the independent check of a robust design; every ``max_*`` must be negative.

    ``max_vertex_lmi``: the largest eigenvalue of the vertex conditions (the region LMI with
    the common ``X`` or each region's ``X_r``, or the extended LMI with ``X_u``, ``G``); ``decay_rate``:
    the largest ``sigma`` that the Lyapunov matrices certify at every vertex
    (``He(A_cl X) + 2 sigma X <= 0``; for ``"parameter"`` ``nan``). ``"switched"`` also has
    ``jump_bound``: the smallest ``mu`` with ``X_r <= mu X_s`` over the pairs that can switch
    (recomputed from the matrices; must not exceed the design's), and ``dwell_time_s``
    (:func:`dwell_time` of it at the decay ``2 decay_rate`` of ``V``).
    """

    lyapunov: str
    min_eig_X: float
    max_vertex_lmi: float
    n_vertex_lmis: int
    decay_rate: float
    jump_bound: float = float("nan")
    dwell_time_s: float = float("nan")

    @property
    def passed(self) -> bool:
        ok = self.min_eig_X > 0.0 and np.isfinite(self.max_vertex_lmi) and self.max_vertex_lmi < 0.0
        if self.lyapunov == "switched":
            ok = ok and np.isfinite(self.dwell_time_s) and self.decay_rate > 0
        return bool(ok)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["passed"] = self.passed
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}


def certify_robust(
    system: UncertainSwitchingSystem,
    region: LMIRegion,
    X: np.ndarray,
    gains: Sequence[np.ndarray],
    *,
    G: np.ndarray | None = None,
    eps: float = float("nan"),
    lyapunov: str | None = None,
    mu: float = float("nan"),
    adjacency: Sequence[tuple[int, int]] | None = None,
    raise_on_failure: bool = True,
) -> RobustCertificate:
    """Check a robust design from its numbers alone, at every vertex ``(i, w, u)``, in NumPy.

    ``lyapunov`` (inferred when ``None``: ``X`` 2-D without ``G`` is ``"common"``, with ``G``
    ``"dilated"``, 3-D with ``G`` ``"parameter"``):

    * ``"common"``: the region block of ``(A_i + dA_u + T_u B_w K_i) X`` and the largest certified decay rate;
    * ``"dilated"`` / ``"parameter"``: the extended LMI with ``G``, ``eps`` and ``L_i = K_i G`` (half-plane
      ``region`` only); ``"dilated"`` also reports the decay that ``X`` certifies directly (by the projection
      of the extended LMI it is at least the region's ``sigma``);
    * ``"switched"`` (``X`` of shape ``(R, n, n)``, one per region, and ``mu``): each region's block with its
      own ``X_r``, the jump bound recomputed over the ``adjacency`` pairs (all pairs by default), which must
      not exceed ``mu``, and the dwell time it needs.
    """
    X = np.asarray(X, dtype=float)
    n = system.n_states
    if len(gains) != len(system.regions):
        raise ConfigError("certify_robust: there must be one gain set per region")
    if not np.all(np.isfinite(X)) or not all(np.all(np.isfinite(K)) for K in gains):
        raise CertificateError("certify_robust: X or a gain has non-finite entries")
    if lyapunov is None:
        lyapunov = ("common" if G is None else "dilated") if X.ndim == 2 else "parameter"
    if lyapunov not in LYAPUNOV_CONDITIONS:
        raise ConfigError(f"certify_robust: lyapunov must be one of {LYAPUNOV_CONDITIONS}, got {lyapunov!r}")
    X = 0.5 * (X + np.swapaxes(X, -1, -2))
    if lyapunov in ("common", "switched"):
        per_region = X[None].repeat(len(system.regions), 0) if lyapunov == "common" else X
        if per_region.shape != (len(system.regions), n, n):
            raise ConfigError(
                f"certify_robust: lyapunov={lyapunov!r} needs X of shape ({n}, {n}) or, switched, "
                f"one per region ({len(system.regions)}, {n}, {n}); got {X.shape}"
            )
        worst, decay, count, min_eig = _region_blocks(system, region, per_region, gains)
        if lyapunov == "common":
            return _finish(RobustCertificate("common", min_eig, worst, count, decay), raise_on_failure)
        if not (np.isfinite(mu) and mu > 1.0):
            raise ConfigError(f"certify_robust: a switched design needs its jump bound mu > 1, got {mu!r}")
        found = jump_bound(per_region, region_pairs(adjacency, len(system.regions))) if min_eig > 0 else float("inf")
        dwell = dwell_time(found, 2.0 * decay) if found <= mu * (1 + 1e-9) and decay > 0 else float("nan")
        return _finish(RobustCertificate("switched", min_eig, worst, count, decay, found, dwell), raise_on_failure)
    if G is None or not np.isfinite(eps) or eps <= 0:
        raise ConfigError(f"certify_robust: lyapunov={lyapunov!r} needs its slack G and eps > 0")
    sigma = halfplane_sigma(region, lyapunov)
    G = np.asarray(G, dtype=float)
    stack = X[None] if lyapunov == "dilated" else X
    if stack.ndim != 3 or stack.shape[1:] != (n, n):
        raise ConfigError(
            f"certify_robust: lyapunov={lyapunov!r} needs X of shape "
            f"{'(n, n)' if lyapunov == 'dilated' else '(L, n, n)'}, got {X.shape}"
        )
    min_eig = float(np.min(np.linalg.eigvalsh(stack)))
    eye = np.eye(n)
    worst, count = -np.inf, 0
    for reg, K in zip(system.regions, gains, strict=False):
        index = np.zeros_like(reg.lyapunov_indices) if lyapunov == "dilated" else reg.lyapunov_indices
        if int(index.max()) + 1 != stack.shape[0]:
            raise ConfigError(
                f"certify_robust: {stack.shape[0]} Lyapunov matrices for {reg.n_lyapunov} Lyapunov indices"
            )
        AG = (vertex_closed_loops(reg, K) + sigma * eye) @ G  # (N, W, U, n, n)
        off = stack[index][None, None] - G.T + eps * AG
        top = np.concatenate([AG + np.swapaxes(AG, -1, -2), off], axis=-1)
        bottom = np.concatenate([np.swapaxes(off, -1, -2), np.broadcast_to(-eps * (G + G.T), off.shape)], axis=-1)
        blocks = np.concatenate([top, bottom], axis=-2).reshape(-1, 2 * n, 2 * n)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(blocks))))
        count += blocks.shape[0]
    decay = float("nan")
    if lyapunov == "dilated" and min_eig > 0:
        decay = _region_blocks(system, LMIRegion.halfplane(0.0), X[None].repeat(len(system.regions), 0), gains)[1]
    return _finish(RobustCertificate(lyapunov, min_eig, worst, count, decay), raise_on_failure)


def _region_blocks(
    system: UncertainSwitchingSystem, region: LMIRegion, X: np.ndarray, gains: Sequence[np.ndarray]
) -> tuple[float, float, int, float]:
    """Largest eigenvalue of the region blocks with each region's ``X_r``, the largest ``sigma`` with
    ``He(A X_r) + 2 sigma X_r <= 0`` at every vertex, the count, and the smallest eigenvalue of the ``X_r``."""
    n = system.n_states
    worst, decay, count = -np.inf, np.inf, 0
    min_eig = float(np.min(np.linalg.eigvalsh(X)))
    for reg, K, X_r in zip(system.regions, gains, X, strict=False):
        closed = vertex_closed_loops(reg, K).reshape(-1, n, n)
        M = closed @ X_r
        worst = max(worst, float(np.max(np.linalg.eigvalsh(region.block_stack(X_r, M)))))
        if min_eig > 0:  # sigma with L^-1 He(A X) L^-T <= -2 sigma I
            L_inv = np.linalg.inv(np.linalg.cholesky(X_r))
            S = L_inv @ (M + np.swapaxes(M, -1, -2)) @ L_inv.T
            decay = min(decay, float(-np.max(np.linalg.eigvalsh(S)) / 2.0))
        count += closed.shape[0]
    return worst, (decay if min_eig > 0 else float("nan")), count, min_eig


def _finish(cert: RobustCertificate, raise_on_failure: bool) -> RobustCertificate:
    if raise_on_failure and not cert.passed:
        extra = (
            f", jump bound {cert.jump_bound:.4g} (must not exceed the design's mu) and decay rate "
            f"{cert.decay_rate:.3g} (must be > 0)"
            if cert.lyapunov == "switched"
            else ""
        )
        raise CertificateError(
            f"robust design refused: its certificate failed (min eig X = {cert.min_eig_X:.3g} must be > 0, "
            f"largest vertex LMI eigenvalue = {cert.max_vertex_lmi:.3g} must be < 0 over "
            f"{cert.n_vertex_lmis} vertices{extra}). Do not use these gains; redesign."
        )
    return cert
