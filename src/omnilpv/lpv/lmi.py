"""A small modelling layer for LMI problems, with two back ends: the synthesis writes its LMIs once against
:class:`Modeller`, and :class:`ClarabelModeller` (default) builds Clarabel's conic form straight from the affine
coefficients (no canonicalisation; a built problem can be solved again with new data) while :class:`CvxpyModeller`
hands the same formulation to cvxpy, the reference that tests and benchmarks compare against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InfeasibleDesignError, SolverError

__all__ = ["Affine", "ClarabelModeller", "CvxpyModeller", "SolveOutcome"]

_SQRT2 = math.sqrt(2.0)


class Affine:
    """A matrix affine in the problem's variables: ``const + sum_k coef[:, :, k] z[idx[k]]``."""

    __array_ufunc__ = None  # make ``ndarray @ Affine`` call Affine.__rmatmul__

    def __init__(self, const: np.ndarray, idx: np.ndarray, coef: np.ndarray) -> None:
        self.const = const
        self.idx = idx
        self.coef = coef

    @property
    def shape(self) -> tuple[int, int]:
        return self.const.shape

    @property
    def T(self) -> Affine:
        return Affine(self.const.T, self.idx, self.coef.transpose(1, 0, 2))

    def __matmul__(self, other: np.ndarray) -> Affine:
        other = np.asarray(other, dtype=float)
        return Affine(self.const @ other, self.idx, np.einsum("rck,cd->rdk", self.coef, other))

    def __rmatmul__(self, other: np.ndarray) -> Affine:
        other = np.asarray(other, dtype=float)
        return Affine(other @ self.const, self.idx, np.einsum("ar,rck->ack", other, self.coef))

    def __mul__(self, scalar: float) -> Affine:
        return Affine(scalar * self.const, self.idx, scalar * self.coef)

    __rmul__ = __mul__

    def __neg__(self) -> Affine:
        return self * -1.0

    def __add__(self, other: Affine | np.ndarray) -> Affine:
        if not isinstance(other, Affine):
            return Affine(self.const + np.asarray(other, dtype=float), self.idx, self.coef)
        if self.idx is other.idx or (self.idx.size == other.idx.size and np.array_equal(self.idx, other.idx)):
            return Affine(self.const + other.const, self.idx, self.coef + other.coef)
        idx = np.union1d(self.idx, other.idx)
        coef = np.zeros(self.const.shape + (idx.size,))
        coef[:, :, np.searchsorted(idx, self.idx)] += self.coef
        coef[:, :, np.searchsorted(idx, other.idx)] += other.coef
        return Affine(self.const + other.const, idx, coef)

    __radd__ = __add__

    def __sub__(self, other: Affine | np.ndarray) -> Affine:
        return self + (-other if isinstance(other, Affine) else -np.asarray(other, dtype=float))

    def __rsub__(self, other: np.ndarray) -> Affine:
        return (-self) + other

    def value(self, z: np.ndarray) -> np.ndarray:
        return self.const + self.coef @ z[self.idx]


def _as_affine(block: Any, shape: tuple[int, int] | None = None) -> Affine:
    if isinstance(block, Affine):
        return block
    const = np.asarray(block, dtype=float)
    if const.ndim == 0 and shape is not None:
        const = np.full(shape, float(const))
    return Affine(np.atleast_2d(const), np.zeros(0, dtype=np.int64), np.zeros(np.atleast_2d(const).shape + (0,)))


def _bmat(blocks: Sequence[Sequence[Any]]) -> Affine:
    rows = [[_as_affine(b) for b in row] for row in blocks]
    heights = [row[0].shape[0] for row in rows]
    widths = [b.shape[1] for b in rows[0]]
    idx = np.unique(np.concatenate([b.idx for row in rows for b in row]))
    const = np.zeros((sum(heights), sum(widths)))
    coef = np.zeros(const.shape + (idx.size,))
    r0 = 0
    for row, h in zip(rows, heights, strict=False):
        c0 = 0
        for b, w in zip(row, widths, strict=False):
            const[r0 : r0 + h, c0 : c0 + w] = b.const
            if b.idx.size:
                coef[r0 : r0 + h, c0 : c0 + w][:, :, np.searchsorted(idx, b.idx)] = b.coef
            c0 += w
        r0 += h
    return Affine(const, idx, coef)


@dataclass(frozen=True)
class SolveOutcome:
    """What a back end returns: variable values by the handle given at creation, and the solver's word."""

    values: dict[int, np.ndarray]
    status: str
    solve_time_s: float
    iterations: int


class ClarabelModeller:
    """Direct Clarabel back end: collects PSD-triangle cones ``s = b - A z``."""

    def __init__(self) -> None:
        self.n_vars = 0
        self._variables: list[Affine] = []
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self._vals: list[np.ndarray] = []
        self._b: list[np.ndarray] = []
        self._cone_sizes: list[int] = []
        self._n_rows = 0
        self._objective = np.zeros(0)

    # -- variables ---------------------------------------------------------
    def _new(self, count: int) -> np.ndarray:
        idx = np.arange(self.n_vars, self.n_vars + count, dtype=np.int64)
        self.n_vars += count
        return idx

    def symmetric(self, n: int) -> tuple[int, Affine]:
        """A symmetric ``n x n`` variable (``n(n+1)/2`` scalars)."""
        iu, ju = np.triu_indices(n)
        idx = self._new(iu.size)
        coef = np.zeros((n, n, iu.size))
        coef[iu, ju, np.arange(iu.size)] = 1.0
        coef[ju, iu, np.arange(iu.size)] = 1.0
        return self._register(Affine(np.zeros((n, n)), idx, coef))

    def matrix(self, rows: int, cols: int) -> tuple[int, Affine]:
        idx = self._new(rows * cols)
        coef = np.eye(rows * cols).reshape(rows, cols, rows * cols)
        return self._register(Affine(np.zeros((rows, cols)), idx, coef))

    def scalar(self) -> tuple[int, Affine]:
        return self.matrix(1, 1)

    def diagonal(self, n: int) -> tuple[int, Affine]:
        """A diagonal ``n x n`` variable (``n`` scalars)."""
        idx = self._new(n)
        coef = np.zeros((n, n, n))
        coef[np.arange(n), np.arange(n), np.arange(n)] = 1.0
        return self._register(Affine(np.zeros((n, n)), idx, coef))

    def structured(self, basis: np.ndarray) -> tuple[int, Affine]:
        """A variable ``sum_k z_k basis[k]`` on the span of the given matrices ``(K, rows, cols)``
        (``K`` scalars), e.g. the matrices a symmetry group leaves unchanged."""
        basis = np.asarray(basis, dtype=float)
        idx = self._new(basis.shape[0])
        return self._register(Affine(np.zeros(basis.shape[1:]), idx, np.moveaxis(basis, 0, -1).copy()))

    def track(self, expr: Affine) -> int:
        """A handle under which the outcome reports the value of ``expr`` (an expression of the variables)."""
        return self._register(expr)[0]

    def _register(self, var: Affine) -> tuple[int, Affine]:
        self._variables.append(var)
        return len(self._variables) - 1, var

    def expression(self, key: int) -> Affine:
        """The variable of handle ``key`` (as returned at its creation), as an expression."""
        return self._variables[key]

    # -- expressions and constraints -----------------------------------------
    bmat = staticmethod(_bmat)

    @staticmethod
    def scaled_identity(scalar: Affine, n: int) -> Affine:
        """``scalar * I_n`` for a 1x1 expression."""
        eye = np.eye(n)
        return Affine(scalar.const[0, 0] * eye, scalar.idx, eye[:, :, None] * scalar.coef[0, 0][None, None, :])

    @staticmethod
    def trace(F: Affine) -> Affine:
        n = F.shape[0]
        diag = np.arange(n)
        return Affine(np.array([[np.trace(F.const)]]), F.idx, F.coef[diag, diag].sum(axis=0)[None, None, :])

    def psd(self, F: Affine, margin: float = 0.0) -> None:
        """``F >= margin I`` (``F`` symmetric)."""
        n = F.shape[0]
        iu, ju = np.triu_indices(n)
        order = np.lexsort((iu, ju))  # column-major upper triangle: by column, then row
        iu, ju = iu[order], ju[order]
        scale = np.where(iu == ju, 1.0, _SQRT2)
        shifted = F.const - margin * np.eye(n)
        self._b.append(scale * shifted[iu, ju])
        # s = svec(F - margin I) = b - A z  =>  A = -svec(coef)
        block = -(scale[:, None] * F.coef[iu, ju, :])
        rows, cols = np.nonzero(block)
        self._rows.append(rows + self._n_rows)
        self._cols.append(F.idx[cols])
        self._vals.append(block[rows, cols])
        self._cone_sizes.append(n)
        self._n_rows += iu.size

    def nsd(self, F: Affine, margin: float = 0.0) -> None:
        """``F <= -margin I``."""
        self.psd(-F, margin)

    def minimize(self, expr: Affine | None) -> None:
        self._objective = np.zeros(self.n_vars)
        if expr is not None:
            np.add.at(self._objective, expr.idx, expr.coef[0, 0])

    # -- solve ---------------------------------------------------------------
    def assemble(self) -> tuple[Any, np.ndarray, np.ndarray, list[int]]:
        """The conic data ``(A, b, q, cone_sizes)`` of ``min q^T z, b - A z in PSD cones``."""
        from scipy import sparse

        A = sparse.csc_matrix(
            (np.concatenate(self._vals), (np.concatenate(self._rows), np.concatenate(self._cols))),
            shape=(self._n_rows, self.n_vars),
        )
        q = self._objective if self._objective.size == self.n_vars else np.zeros(self.n_vars)
        return A, np.concatenate(self._b), q, list(self._cone_sizes)

    def solve(self, *, tol: float = 1e-8, max_iter: int = 200, data: tuple | None = None) -> SolveOutcome:
        """Solve with Clarabel; ``data`` replaces the assembled ``(A, b, q, cone_sizes)`` (same variables)."""
        A, b, q, cone_sizes = self.assemble() if data is None else data
        z, status, elapsed, iterations = solve_conic(A, b, q, cone_sizes, tol=tol, max_iter=max_iter)
        values = {k: v.value(z) for k, v in enumerate(self._variables)}
        return SolveOutcome(values, status, elapsed, iterations)


def solve_conic(
    A: Any, b: np.ndarray, q: np.ndarray, cone_sizes: Sequence[int], *, tol: float = 1e-8, max_iter: int = 200
) -> tuple[np.ndarray, str, float, int]:
    """``min q^T z  s.t.  b - A z`` in PSD-triangle cones, with Clarabel; returns ``(z, status, time, iters)``."""
    import clarabel
    from scipy import sparse

    n_vars = A.shape[1]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    settings.max_iter = max_iter
    # Every cone here is a small dense LMI block: chordal decomposition only adds work.
    settings.chordal_decomposition_enable = False
    # Measured on the paper's problems: presolve finds nothing to remove, and iterative refinement of
    # the KKT solves costs a quarter of the time for no change that the certificate can see.
    settings.presolve_enable = False
    settings.iterative_refinement_enable = False
    cones = [clarabel.PSDTriangleConeT(n) for n in cone_sizes]
    start = time.perf_counter()
    solution = clarabel.DefaultSolver(sparse.csc_matrix((n_vars, n_vars)), q, A.tocsc(), b, cones, settings).solve()
    elapsed = time.perf_counter() - start
    status = _CLARABEL_STATUS.get(str(solution.status).split(".")[-1], "error")
    return np.asarray(solution.x, dtype=float), status, elapsed, int(getattr(solution, "iterations", -1))


#: Clarabel's statuses mapped explicitly onto the three outcomes the synthesis knows.
_CLARABEL_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded",
    "MaxIterations": "max_iterations",
    "MaxTime": "max_time",
    "NumericalError": "numerical_error",
    "InsufficientProgress": "insufficient_progress",
    "CallbackTerminated": "error",
    "Unsolved": "error",
}


class CvxpyModeller:
    """Reference back end: the same formulation handed to cvxpy."""

    def __init__(self, solver: str = "CLARABEL") -> None:
        import cvxpy as cp

        self._cp = cp
        self.solver = solver
        self._variables: list[Any] = []
        self._constraints: list[Any] = []
        self._objective: Any = None

    def _register(self, var: Any) -> tuple[int, Any]:
        self._variables.append(var)
        return len(self._variables) - 1, var

    def expression(self, key: int) -> Any:
        """The variable of handle ``key`` (as returned at its creation)."""
        return self._variables[key]

    def symmetric(self, n: int) -> tuple[int, Any]:
        return self._register(self._cp.Variable((n, n), symmetric=True))

    def matrix(self, rows: int, cols: int) -> tuple[int, Any]:
        return self._register(self._cp.Variable((rows, cols)))

    def scalar(self) -> tuple[int, Any]:
        return self._register(self._cp.Variable((1, 1)))

    def diagonal(self, n: int) -> tuple[int, Any]:
        return self._register(self._cp.Variable((n, n), diag=True))

    def bmat(self, blocks: Sequence[Sequence[Any]]) -> Any:
        return self._cp.bmat(blocks)

    def trace(self, F: Any) -> Any:
        return self._cp.trace(F)

    def scaled_identity(self, scalar: Any, n: int) -> Any:
        return scalar[0, 0] * np.eye(n)

    def psd(self, F: Any, margin: float = 0.0) -> None:
        n = F.shape[0]
        self._constraints.append(0.5 * (F + F.T) >> margin * np.eye(n))

    def nsd(self, F: Any, margin: float = 0.0) -> None:
        n = F.shape[0]
        self._constraints.append(0.5 * (F + F.T) << -margin * np.eye(n))

    def minimize(self, expr: Any | None) -> None:
        self._objective = expr

    def solve(self, *, tol: float = 1e-8, max_iter: int = 200) -> SolveOutcome:
        cp = self._cp
        objective = cp.Minimize(0 if self._objective is None else cp.sum(self._objective))
        problem = cp.Problem(objective, self._constraints)
        start = time.perf_counter()
        try:
            problem.solve(solver=self.solver)
        except cp.error.SolverError as exc:
            return SolveOutcome({}, f"error: {exc}", time.perf_counter() - start, -1)
        elapsed = time.perf_counter() - start
        # None where cvxpy left a variable without a value (a failed solve); read after raise_for_status
        values: dict[int, Any] = {
            k: (None if v.value is None else np.atleast_2d(v.value)) for k, v in enumerate(self._variables)
        }
        return SolveOutcome(values, str(problem.status), elapsed, -1)


def raise_for_status(outcome: SolveOutcome, what: str) -> None:
    """Turn a solver status into the package's exceptions (explicit mapping, no guessing)."""
    if outcome.status in ("optimal", "optimal_inaccurate"):
        return
    if outcome.status in ("infeasible", "infeasible_inaccurate"):
        raise InfeasibleDesignError(f"{what} are infeasible (solver status {outcome.status!r})")
    raise SolverError(
        f"{what}: the solver stopped with status {outcome.status!r}; "
        "try another objective, another margin, or formulation='cvxpy'"
    )
