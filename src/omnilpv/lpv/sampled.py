"""The sampled-data loop: zero-order-hold discretisation of polytopic closed loops
``Phi = I + Lambda (A + B K)`` and its certificate, the evidence at the vertices (:func:`zoh_contraction`) and
the bound that proves a contraction ``||Phi||_P < 1`` over the whole polytope (:func:`proven_contraction`,
:func:`certified_min_rate`); the derivation is in ``docs/theory/lyapunov.md``."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError

__all__ = [
    "expm_stack",
    "zoh_closed_loops",
    "zoh_blocks",
    "p_norms",
    "zoh_contraction",
    "proven_contraction",
    "certified_min_rate",
    "SampledDataCertificate",
    "sampled_data_certificate",
]


def _stack(name: str, M: np.ndarray, n: int | None = None) -> np.ndarray:
    M = np.asarray(M, dtype=float)
    if M.ndim == 2:
        M = M[None]
    if M.ndim != 3 or M.shape[1] != M.shape[2] or (n is not None and M.shape[1] != n) or not np.all(np.isfinite(M)):
        raise ConfigError(f"{name} must be a finite stack of square matrices (S, n, n), got shape {M.shape}")
    return M


def expm_stack(M: np.ndarray) -> np.ndarray:
    """``e^M`` for a stack ``(S, n, n)`` by scaling and squaring with a degree-16 Taylor polynomial.

    After scaling, ``||M / 2^s||_1 <= 1/2`` and the truncation error is below
    ``0.5^17 / 17! < 3e-20`` relative: at rounding level. Vectorised over the stack (SciPy's
    ``expm`` handles stacks one matrix at a time).
    """
    M = np.asarray(M, dtype=float)
    norm = float(np.max(np.sum(np.abs(M), axis=-2))) if M.size else 0.0
    squarings = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    scaled = M / 2.0**squarings
    eye = np.broadcast_to(np.eye(M.shape[-1]), M.shape)
    out, term = eye.copy(), eye.copy()
    for k in range(1, 17):
        term = term @ scaled / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def zoh_closed_loops(A: np.ndarray, BK: np.ndarray, h: float) -> np.ndarray:
    """``Phi = e^(A h) + Lambda B K`` for stacks ``A``, ``BK`` of shape ``(S, n, n)``,
    ``Lambda = int_0^h e^(A s) ds``.

    The top blocks of the exponential of ``[[A, B K], [0, 0]] h`` (Van Loan), computed on the ``n x n``
    blocks: ``e^(A h)`` and ``Lambda`` depend on ``A`` alone, so they are computed once per distinct
    ``A`` of the stack (vertex stacks repeat each plant over the inputs and the regions).
    """
    A = _stack("A", A)
    BK = _stack("BK", BK, A.shape[1])
    if not (math.isfinite(h) and h > 0):
        raise ConfigError(f"zoh_closed_loops: the sample period h must be a finite number > 0, got {h!r}")
    if A.shape[0] != BK.shape[0]:
        raise ConfigError(f"zoh_closed_loops: A and BK must be stacks of the same length, got {A.shape} and {BK.shape}")
    distinct, inverse = _distinct(A)
    E, Lam = zoh_blocks(distinct, h)
    return E[inverse] + Lam[inverse] @ BK


def _distinct(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct matrices of a stack (bit for bit) and the index of each entry among them."""
    flat = A.reshape(len(A), -1)
    keys = flat @ (1.0 + np.arange(flat.shape[1]) / flat.shape[1])  # equal matrices, equal keys
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    if np.array_equal(flat[first][inverse], flat):
        return A[first], inverse.ravel()
    index: dict[bytes, int] = {}  # two distinct matrices share a key: compare them whole
    rows: list[int] = []
    inverse = np.empty(len(A), dtype=np.int64)
    for k, M in enumerate(np.ascontiguousarray(flat)):
        inverse[k] = index.setdefault(M.tobytes(), len(rows))
        if inverse[k] == len(rows):
            rows.append(k)
    return A[rows], inverse


def zoh_blocks(A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``e^(A h)`` and ``Lambda = int_0^h e^(A s) ds`` for a stack ``(S, n, n)``: the degree-16 Taylor
    polynomials of both at ``h / 2^s`` with ``||A h / 2^s||_1 <= 1/2`` (as :func:`expm_stack`), then ``s``
    doublings ``Lambda <- (I + E) Lambda``, ``E <- E E``."""
    A = _stack("A", A)
    norm = float(np.max(np.sum(np.abs(A), axis=-2))) * h if A.size else 0.0
    squarings = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    tau = h / 2.0**squarings
    scaled = A * tau
    eye = np.broadcast_to(np.eye(A.shape[-1]), A.shape)
    E, term = eye.copy(), eye.copy()
    Lam = eye * tau  # tau sum_k (A tau)^k / (k + 1)!
    for k in range(1, 17):
        term = term @ scaled / k
        E = E + term
        Lam = Lam + term * (tau / (k + 1))
    for _ in range(squarings):
        Lam = Lam + E @ Lam
        E = E @ E
    return E, Lam


def p_norms(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``||M||_P = ||L^-1 M L||_2`` with ``X = L L^T`` (``P = X^-1``), for a stack ``(S, n, n)``: the square
    root of the largest eigenvalue of ``N^T N``, ``N = L^-1 M L``."""
    L = np.linalg.cholesky(0.5 * (X + X.T))
    L_inv = np.linalg.inv(L)
    return _spectral_norms(L_inv @ _stack("M", M, X.shape[0]) @ L)


def _spectral_norms(N: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(np.linalg.eigvalsh(np.swapaxes(N, -1, -2) @ N)[:, -1], 0.0))


def zoh_contraction(A: np.ndarray, BK: np.ndarray, X: np.ndarray, h: float) -> float:
    """Largest ``||Phi||_P`` of the exact discretisations of the given closed loops (evidence, not proof)."""
    return float(np.max(p_norms(zoh_closed_loops(A, BK, h), X)))


def proven_contraction(A: np.ndarray, BK: np.ndarray, X: np.ndarray, h: float) -> float:
    """An upper bound of ``||Phi||_P`` on the whole polytope whose *vertices* are ``A + B K``
    (``docs/theory/lyapunov.md``)."""
    A = _stack("A", A)
    closed = A + _stack("BK", BK, A.shape[1])
    a = float(np.max(p_norms(A, X)))
    c = float(np.max(p_norms(closed, X)))
    first = float(np.max(p_norms(np.eye(A.shape[1]) + h * closed, X)))
    ha = h * a
    remainder = (math.expm1(ha) - ha) / a if a > 0 else 0.0
    return first + c * remainder


def certified_min_rate(
    A: np.ndarray,
    BK: np.ndarray,
    X: np.ndarray,
    *,
    contraction: float = 1.0,
    exact: bool = False,
    upper_hz: float = 1e6,
    rtol: float = 1e-2,
) -> float:
    """Lowest rate [Hz] at which the bound (or, with ``exact``, the vertex discretisations) gives
    ``||Phi||_P < contraction``; ``inf`` when not even ``upper_hz`` does.

    The first-order term ``||I + h A_cl||_P`` falls below one for small ``h`` exactly when
    ``He(P A_cl) < 0``; the bound is then below ``contraction`` on an interval ``(0, h*)``, found by
    bisection on ``log h`` to ``rtol`` (the bound grows with ``h`` once past its minimum; the search
    starts from ``upper_hz``).
    """
    A = _stack("A", A)
    BK = _stack("BK", BK, A.shape[1])
    if exact:

        def check(h: float) -> float:
            return zoh_contraction(A, BK, X, h)
    else:  # only the first-order term depends on h: the norms a and c once
        closed = A + BK
        a, c = float(np.max(p_norms(A, X))), float(np.max(p_norms(closed, X)))
        L = np.linalg.cholesky(0.5 * (X + X.T))
        scaled = np.linalg.inv(L) @ closed @ L

        def check(h: float) -> float:
            first = float(np.max(_spectral_norms(np.eye(A.shape[1]) + h * scaled)))
            return first + (c * (math.expm1(h * a) - h * a) / a if a > 0 else 0.0)

    if check(1.0 / upper_hz) >= contraction:
        return math.inf
    lo, hi = math.log(1.0 / upper_hz), math.log(1.0)  # h from 1/upper_hz to 1 s
    if check(math.exp(hi)) < contraction:
        return 1.0
    while hi - lo > rtol:
        mid = 0.5 * (lo + hi)
        if check(math.exp(mid)) < contraction:
            lo = mid
        else:
            hi = mid
    return 1.0 / math.exp(lo)


@dataclass(frozen=True)
class SampledDataCertificate:
    """The sampled loop at ``rate_hz``: contractions of ``V = e^T X^-1 e`` per sample, and certified rates."""

    rate_hz: float
    proven_contraction: float
    vertex_contraction: float
    proven_min_rate_hz: float
    vertex_min_rate_hz: float

    @property
    def proven(self) -> bool:
        return bool(self.proven_contraction < 1.0)

    @property
    def discrete_decay_rate(self) -> float:
        """``-ln(rho) rate`` [1/s]: the decay rate of ``sqrt(V)`` that the proof gives at this rate."""
        return -math.log(self.proven_contraction) * self.rate_hz if self.proven else float("nan")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out.update(proven=self.proven, discrete_decay_rate=self.discrete_decay_rate)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def sampled_data_certificate(A: np.ndarray, BK: np.ndarray, X: np.ndarray, rate_hz: float) -> SampledDataCertificate:
    """Both checks at ``rate_hz`` and both minimum rates, for the vertex closed loops ``A + B K``."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"sampled_data_certificate: rate_hz must be a finite number > 0, got {rate_hz!r}")
    h = 1.0 / rate_hz
    return SampledDataCertificate(
        rate_hz=float(rate_hz),
        proven_contraction=proven_contraction(A, BK, X, h),
        vertex_contraction=zoh_contraction(A, BK, X, h),
        proven_min_rate_hz=certified_min_rate(A, BK, X),
        vertex_min_rate_hz=certified_min_rate(A, BK, X, exact=True),
    )
