"""Discrete-time robust state feedback with the dilated LMIs of de Oliveira, Bernussou and Geromel (1999):
every closed loop ``A_v + B_v K`` of the vertex systems (e.g. the exact zero-order-hold discretisations,
:func:`zoh_vertices`) in a disk ``|z - c| < r``, the smallest radius by bisection on a problem built once, and
the NumPy re-check :func:`certify_discrete`; why it holds and what it does not cover: ``docs/theory/lyapunov.md``."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from ..errors import CertificateError, ConfigError, InfeasibleDesignError, SolverError
from ..validate import number
from .lmi import ClarabelModeller, raise_for_status
from .problem import AffineFamily, bisect_largest
from .sampled import expm_stack

__all__ = [
    "zoh_vertices",
    "DiscreteFeedback",
    "DiscreteCertificate",
    "synthesize_discrete",
    "certify_discrete",
    "discrete_min_radius",
]


def _vertices(A_d: np.ndarray, B_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    A = np.asarray(A_d, dtype=float)
    B = np.asarray(B_d, dtype=float)
    if A.ndim == 2:
        A, B = A[None], B[None]
    if (
        A.ndim != 3
        or A.shape[1] != A.shape[2]
        or B.ndim != 3
        or B.shape[:2] != A.shape[:2]
        or not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)))
    ):
        raise ConfigError(
            f"discrete vertices: A_d must be (V, n, n) and B_d (V, n, m), finite; got {A.shape} and {B.shape}"
        )
    return A, B


def zoh_vertices(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of every vertex: ``A_d = e^(A h)``, ``B_d = int_0^h e^(A s) ds B``.

    One exponential of ``[[A, B], [0, 0]] h`` per vertex (Van Loan), vectorised.
    """
    A, B = _vertices(A, B)
    number("zoh_vertices: h (sample period)", h, minimum=0.0, exclusive=True, unit="s")
    n, m = A.shape[1], B.shape[2]
    F = np.zeros((A.shape[0], n + m, n + m))
    F[:, :n, :n], F[:, :n, n:] = A, B
    E = expm_stack(F * h)
    return E[:, :n, :n], E[:, :n, n:]


@dataclass(frozen=True, eq=False)
class DiscreteFeedback:
    """Solution of the discrete dilated LMIs: the gain ``K`` ``(m, n)``, ``X`` ``(V, n, n)`` (one per vertex,
    or one for ``"common"``) and the slack ``G``, for the disk ``|z - center| < radius``."""

    K: np.ndarray
    X: np.ndarray
    G: np.ndarray
    center: float
    radius: float
    lyapunov: str
    status: str
    solve_time_s: float


def _check_disk(center: float, radius: float) -> tuple[float, float]:
    c = number("center (of the disk |z - center| < radius)", center)
    r = number("radius (of the disk |z - center| < radius)", radius, minimum=0.0, exclusive=True)
    if abs(c) + r > 1.0 + 1e-12:
        raise ConfigError(
            f"the disk |z - {c:g}| < {r:g} leaves the unit disk: it would not imply stability "
            "(need |center| + radius <= 1)"
        )
    return c, r


def _formulate(
    modeller: Any,
    A: np.ndarray,
    B: np.ndarray,
    center: float,
    radius: float,
    lyapunov: str,
    margin: float,
    gain_bound: float | None,
) -> tuple[list[int], int, int]:
    n, m = A.shape[1], B.shape[2]
    eye = np.eye(n)
    xs = [modeller.symmetric(n) for _ in range(1 if lyapunov == "common" else A.shape[0])]
    g_key, G = modeller.matrix(n, n)
    l_key, L = modeller.matrix(m, n)
    modeller.minimize(None)
    for _, X in xs:
        modeller.psd(X - eye)  # fixes the scale (the LMI is homogeneous in X, G, L)
    for v in range(A.shape[0]):
        X = xs[0 if lyapunov == "common" else v][1]
        M = (A[v] - center * eye) @ G + B[v] @ L
        modeller.psd(modeller.bmat([[radius * X, M], [M.T, radius * (G + G.T - X)]]), margin)
    if gain_bound is not None:  # L^T L <= g^2 (G + G^T - I) <= g^2 G^T G, hence ||L G^-1|| <= g
        modeller.psd(modeller.bmat([[G + G.T - eye, L.T], [L, gain_bound**2 * np.eye(m)]]))
    return [k for k, _ in xs], g_key, l_key


def _check(lyapunov: str, margin: float, gain_bound: float | None) -> None:
    if lyapunov not in ("parameter", "common"):
        raise ConfigError(f"synthesize_discrete: lyapunov must be 'parameter' or 'common', got {lyapunov!r}")
    number("margin", margin, minimum=0.0)
    if gain_bound is not None:
        number("gain_bound", gain_bound, minimum=0.0, exclusive=True)


def _recover(
    outcome: Any, keys: tuple[list[int], int, int], center: float, radius: float, lyapunov: str, elapsed: float
) -> DiscreteFeedback:
    x_keys, g_key, l_key = keys
    G = np.asarray(outcome.values[g_key], dtype=float)
    X = np.array([0.5 * (outcome.values[k] + outcome.values[k].T) for k in x_keys])
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(X))):
        raise SolverError("synthesize_discrete: the solver returned non-finite matrices")
    K = np.asarray(outcome.values[l_key], dtype=float) @ np.linalg.inv(G)
    return DiscreteFeedback(K, X, G, center, radius, lyapunov, outcome.status, elapsed)


def synthesize_discrete(
    A_d: np.ndarray,
    B_d: np.ndarray,
    *,
    center: float = 0.0,
    radius: float = 1.0,
    lyapunov: Literal["parameter", "common"] = "parameter",
    margin: float = 1e-7,
    gain_bound: float | None = None,
) -> DiscreteFeedback:
    """One gain ``K`` placing every ``A_v + B_v K`` in ``|z - center| < radius`` (``docs/theory/lyapunov.md``).

    Raises
    ------
    InfeasibleDesignError
        When the LMIs have no solution.
    """
    A, B = _vertices(A_d, B_d)
    c, r = _check_disk(center, radius)
    _check(lyapunov, margin, gain_bound)
    modeller = ClarabelModeller()
    keys = _formulate(modeller, A, B, c, r, lyapunov, margin, gain_bound)
    outcome = modeller.solve()
    raise_for_status(outcome, f"the discrete dilated LMIs for |z - {c:g}| < {r:g}")
    return _recover(outcome, keys, c, r, lyapunov, outcome.solve_time_s)


def discrete_min_radius(
    A_d: np.ndarray,
    B_d: np.ndarray,
    *,
    center: float = 0.0,
    lyapunov: Literal["parameter", "common"] = "parameter",
    tol: float = 1e-4,
    margin: float = 1e-7,
    gain_bound: float | None = None,
) -> tuple[float, DiscreteFeedback]:
    """Smallest disk radius about ``center`` that one gain reaches, by bisection on a problem built once
    (the radius multiplies ``X_v`` and ``G`` only, so the conic data is affine in it)."""
    A, B = _vertices(A_d, B_d)
    c = number("center (of the disk |z - center| < radius)", center, minimum=-1.0, maximum=1.0, exclusive=True)
    _check(lyapunov, margin, gain_bound)
    top = 1.0 - abs(c)  # the largest disk about c inside the unit disk
    if top <= 0:
        raise ConfigError(f"center must lie inside the unit disk (|center| < 1), got {center!r}")

    def build(modeller: Any, r: float) -> Any:
        keys = _formulate(modeller, A, B, c, r, lyapunov, margin, gain_bound)
        return lambda outcome, elapsed: keys

    family = AffineFamily(build, points=(0.5, 1.0))

    def solve(shrink: float) -> DiscreteFeedback | None:  # shrink = 1 - r / top: feasibility falls with it
        r = top * (1.0 - shrink)
        found = family.solve(r)
        return None if found is None else _recover(found[0], found[1], c, r, lyapunov, family.elapsed)

    try:
        shrink, best = bisect_largest(solve, 0.0, 1.0 - tol, tol / top, "the discrete dilated LMIs")
    except InfeasibleDesignError:
        raise InfeasibleDesignError(f"no gain places every vertex in |z - {c:g}| < {top:g}") from None
    return best.radius, best


@dataclass(frozen=True)
class DiscreteCertificate:
    """The independent check: ``max_lmi`` (largest eigenvalue of minus each vertex LMI, must be < 0),
    ``min_eig_X`` (> 0), and the largest ``|lambda - center|`` of the vertex closed loops (``< radius``)."""

    max_lmi: float
    min_eig_X: float
    max_vertex_distance: float
    radius: float
    n_vertices: int

    @property
    def passed(self) -> bool:
        return bool(self.min_eig_X > 0 and self.max_lmi < 0 and self.max_vertex_distance < self.radius)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["passed"] = self.passed
        return out


def certify_discrete(
    A_d: np.ndarray, B_d: np.ndarray, feedback: DiscreteFeedback, *, raise_on_failure: bool = True
) -> DiscreteCertificate:
    """Re-check a discrete design from ``K``, ``X``, ``G`` (with ``L = K G``) in NumPy; the vertex
    eigenvalues are checked directly too."""
    A, B = _vertices(A_d, B_d)
    K, X, G = (np.asarray(v, dtype=float) for v in (feedback.K, feedback.X, feedback.G))
    c, r = _check_disk(feedback.center, feedback.radius)
    n = A.shape[1]
    if X.shape[0] not in (1, A.shape[0]):
        raise ConfigError(f"certify_discrete: {X.shape[0]} Lyapunov matrices for {A.shape[0]} vertices")
    Xv = np.broadcast_to(X, (A.shape[0], n, n)) if X.shape[0] == 1 else X
    M = (A - c * np.eye(n)) @ G + B @ (K @ G)
    blocks = np.concatenate(
        [np.concatenate([r * Xv, M], axis=-1), np.concatenate([np.swapaxes(M, -1, -2), r * (G + G.T - Xv)], axis=-1)],
        axis=-2,
    )
    closed = A + B @ K
    distance = float(np.max(np.abs(np.linalg.eigvals(closed) - c)))
    cert = DiscreteCertificate(
        float(np.max(np.linalg.eigvalsh(-blocks))), float(np.min(np.linalg.eigvalsh(X))), distance, r, int(A.shape[0])
    )
    if raise_on_failure and not cert.passed:
        raise CertificateError(
            f"discrete design refused: its certificate failed (largest eigenvalue of minus a vertex LMI "
            f"{cert.max_lmi:.3g} must be < 0, min eig X {cert.min_eig_X:.3g} > 0, vertex eigenvalues within "
            f"{distance:.4g} of {c:g}, must be < {r:g}). Redesign."
        )
    return cert
