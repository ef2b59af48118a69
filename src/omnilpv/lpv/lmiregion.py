"""LMI regions of the complex plane (Chilali and Gahinet, 1996), equations (30)-(32).
``D = {z : f_D(z) = alpha + z beta + conj(z) beta^T < 0}``. A matrix ``A_cl`` has
all its eigenvalues in ``D`` if there is ``X > 0`` with
``[alpha_kl X + beta_kl A_cl X + beta_lk X A_cl^T]_kl < 0``, the block matrix of
(37) and (45).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..validate import number

__all__ = ["LMIRegion"]


@dataclass(frozen=True, eq=False)
class LMIRegion:
    """An LMI region given by its characteristic matrices ``alpha`` (symmetric) and ``beta``.

    Build one with :meth:`halfplane`, :meth:`disk` or :meth:`sector` and combine
    them with :meth:`intersect`.
    """

    alpha: np.ndarray
    beta: np.ndarray
    description: str = ""

    def __post_init__(self) -> None:
        alpha = np.atleast_2d(np.asarray(self.alpha, dtype=float))
        beta = np.atleast_2d(np.asarray(self.beta, dtype=float))
        if alpha.shape != beta.shape or alpha.shape[0] != alpha.shape[1]:
            raise ConfigError(f"LMIRegion: alpha {alpha.shape} and beta {beta.shape} must be square of one size")
        if not np.allclose(alpha, alpha.T):
            raise ConfigError("LMIRegion: alpha must be symmetric")
        object.__setattr__(self, "alpha", alpha)
        object.__setattr__(self, "beta", beta)

    @property
    def order(self) -> int:
        return int(self.alpha.shape[0])

    @classmethod
    def halfplane(cls, sigma: float) -> LMIRegion:
        """``Re z < -sigma``: ``alpha = 2 sigma``, ``beta = 1`` (the paper's region with sigma = 0.1)."""
        number("LMIRegion.halfplane: sigma", sigma)
        return cls(np.array([[2.0 * sigma]]), np.array([[1.0]]), f"Re z < {-sigma:g}")

    @classmethod
    def disk(cls, *, center: float, radius: float) -> LMIRegion:
        """``|z - center| < radius`` for a real ``center``."""
        number("LMIRegion.disk: center", center)
        number("LMIRegion.disk: radius", radius, minimum=0.0, exclusive=True)
        q = -center
        return cls(
            np.array([[-radius, q], [q, -radius]]), np.array([[0.0, 1.0], [0.0, 0.0]]), f"|z - {center:g}| < {radius:g}"
        )

    @classmethod
    def sector(cls, half_angle: float) -> LMIRegion:
        """Conic sector ``|arg(-z)| < half_angle`` around the negative real axis (damping ratio)."""
        if not (0.0 < half_angle < math.pi / 2):
            raise ConfigError(f"LMIRegion.sector: half_angle must be in (0, pi/2) rad, got {half_angle!r}")
        s, c = math.sin(half_angle), math.cos(half_angle)
        return cls(np.zeros((2, 2)), np.array([[s, c], [-c, s]]), f"|arg(-z)| < {half_angle:g}")

    def intersect(self, other: LMIRegion) -> LMIRegion:
        """The intersection of two LMI regions (block-diagonal characteristic matrices)."""

        def diag(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            out = np.zeros((a.shape[0] + b.shape[0],) * 2)
            out[: a.shape[0], : a.shape[0]] = a
            out[a.shape[0] :, a.shape[0] :] = b
            return out

        return LMIRegion(
            diag(self.alpha, other.alpha), diag(self.beta, other.beta), f"{self.description} and {other.description}"
        )

    def characteristic(self, z: complex) -> np.ndarray:
        """``f_D(z)`` of (31), a Hermitian matrix."""
        return self.alpha + z * self.beta + np.conj(z) * self.beta.T

    def margins(self, z: complex | np.ndarray) -> np.ndarray:
        """Largest eigenvalue of ``f_D(z)`` for every ``z``; negative exactly inside the region."""
        z = np.asarray(z, dtype=complex).ravel()[:, None, None]
        f = self.alpha[None] + z * self.beta[None] + np.conj(z) * self.beta.T[None]
        if self.order == 1:  # a 1x1 Hermitian matrix is its own (real) eigenvalue
            return f[:, 0, 0].real
        return np.linalg.eigvalsh(f)[:, -1]

    def contains(self, z: complex | np.ndarray) -> bool | np.ndarray:
        """True where ``z`` lies in the (open) region."""
        inside = self.margins(z) < 0.0
        return bool(inside[0]) if np.ndim(z) == 0 else inside.reshape(np.shape(z))

    def block_stack(self, X: np.ndarray, M: np.ndarray) -> np.ndarray:
        """:meth:`block` for a stack ``M`` of shape ``(S, n, n)`` at once (NumPy only)."""
        m, n = self.order, X.shape[0]
        # out[s, k, i, l, j] = alpha_kl X_ij + beta_kl M_sij + beta_lk M_sji, by broadcasting
        a, b, bt = (c[None, :, None, :, None] for c in (self.alpha, self.beta, self.beta.T))
        Mt = np.swapaxes(M, -1, -2)
        out = a * X[None, None, :, None, :] + b * M[:, None, :, None, :] + bt * Mt[:, None, :, None, :]
        return out.reshape(M.shape[0], m * n, m * n)

    def block(self, X: Any, M: Any, *, bmat: Callable[[list[list[Any]]], Any] = np.block) -> Any:
        """The block matrix ``[alpha_kl X + beta_kl M + beta_lk M^T]`` of (32), (37), (45).

        ``M`` stands for ``A_cl X`` (in synthesis ``A_i X + B_w Gamma_i``). Works on
        NumPy arrays (``bmat=np.block``) and on cvxpy expressions (``bmat=cvxpy.bmat``),
        so synthesis and certificate build the very same matrix.
        """
        m = self.order
        return bmat(
            [[self.alpha[k, l] * X + self.beta[k, l] * M + self.beta[l, k] * M.T for l in range(m)] for k in range(m)]
        )
