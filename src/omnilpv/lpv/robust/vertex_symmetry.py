"""Symmetries inside one region of an uncertain switching system: pairs ``(S, P)`` of signed permutations of the
states and of the inputs with ``S A_i S^T = A_i'``, ``S dA_u S^T = dA_u'`` and ``S T_u B_w P = T_u' B_w'``, which
map the vertex set onto itself; invariant solutions ``X = S X S^T``, ``Gamma_i' = P^T Gamma_i S^T`` then satisfy
a vertex LMI exactly when they satisfy its image, so one vertex per orbit is written (``docs/theory/lyapunov.md``;
the robot's quadrant has a group of 16, orbits of 4 vertices)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .uncertain import UncertainRegion

__all__ = ["VertexSymmetry", "find_vertex_symmetry", "MAX_CANDIDATES"]

#: Most signed state permutations :func:`find_vertex_symmetry` tries (states that look alike, times the signs);
#: beyond it the search returns the identity and every vertex is written. The robot's six states try 256.
MAX_CANDIDATES = 20_000


@dataclass(frozen=True, eq=False)
class VertexSymmetry:
    """The group: ``states[g]`` ``(n, n)`` and ``inputs[g]`` ``(m, m)`` signed permutations, ``gain_map[g, i]``
    the scheduling vertex ``i`` goes to and ``vertex_map[g, u, w]`` the ``(u', w')`` of ``(u, w)``."""

    states: tuple[np.ndarray, ...]
    inputs: tuple[np.ndarray, ...]
    gain_map: np.ndarray
    vertex_map: np.ndarray

    @property
    def order(self) -> int:
        return len(self.states)

    def vertex_orbits(self) -> list[tuple[tuple[int, int, int], int]]:
        """One ``(i, u, w)`` per orbit of the scheduling x uncertainty x input vertices, in index order, with the
        orbit's size."""
        n_gain, n_unc, n_inp = self.gain_map.shape[1], self.vertex_map.shape[1], self.vertex_map.shape[2]
        seen = np.zeros((n_gain, n_unc, n_inp), dtype=bool)
        reps = []
        for i, u, w in itertools.product(range(n_gain), range(n_unc), range(n_inp)):
            if seen[i, u, w]:
                continue
            orbit = {(int(self.gain_map[g, i]), *map(int, self.vertex_map[g, u, w])) for g in range(self.order)}
            for vertex in orbit:
                seen[vertex] = True
            reps.append(((i, u, w), len(orbit)))
        return reps

    def gain_orbits(self) -> list[tuple[int, list[int], dict[int, int]]]:
        """``(i0, stabiliser, image)`` per orbit of the scheduling vertices: the representative, the group
        elements that fix it, and for each vertex of the orbit one element that maps ``i0`` onto it."""
        out = []
        done: set[int] = set()
        for i0 in range(self.gain_map.shape[1]):
            if i0 in done:
                continue
            image: dict[int, int] = {}
            for g in range(self.order):
                image.setdefault(int(self.gain_map[g, i0]), g)
            stabiliser = [g for g in range(self.order) if self.gain_map[g, i0] == i0]
            out.append((i0, stabiliser, image))
            done |= set(image)
        return out


def _match(moved: np.ndarray, targets: np.ndarray, atol: float) -> np.ndarray | None:
    """Index of the target equal (to ``atol`` entrywise) to each moved matrix, or ``None`` if one has none.

    Candidates come from a projection of each matrix on a fixed direction (equal matrices project within
    ``atol`` times the direction's 1-norm), sorted; each candidate is then compared entrywise.
    """
    flat_t, flat_m = targets.reshape(len(targets), -1), moved.reshape(len(moved), -1)
    direction = np.cos(np.arange(flat_t.shape[1]) * 1.2345) + 1.5
    key_t, key_m = flat_t @ direction, flat_m @ direction
    order = np.argsort(key_t)
    reach = atol * float(np.sum(np.abs(direction))) * 2.0
    lo = np.searchsorted(key_t[order], key_m - reach, side="left")
    hi = np.searchsorted(key_t[order], key_m + reach, side="right")
    if np.all(hi > lo):  # the usual case: the first candidate of each window is the one
        first = order[np.minimum(lo, len(order) - 1)]
        if np.all(np.abs(flat_t[first] - flat_m) <= atol):
            return first
    out = np.empty(len(moved), dtype=np.int64)
    for k in range(len(moved)):
        candidates = order[lo[k] : hi[k]]
        close = candidates[np.all(np.abs(flat_t[candidates] - flat_m[k]) <= atol, axis=1)]
        if close.size == 0:
            return None
        out[k] = close[0]
    return out


def _signatures(square: Sequence[np.ndarray], rows: Sequence[np.ndarray], vectors: Sequence[np.ndarray]) -> list:
    """What a state permutation must preserve: per state, the sorted absolute entries of its rows and columns of
    each ``square`` stack, of its rows of each ``rows`` stack, and its entry of each vector."""
    n = square[0].shape[-1]

    def entries(M: np.ndarray) -> tuple:
        return tuple(np.round(np.sort(np.abs(M).ravel()), 9))

    return [
        tuple(entries(M[:, k, :]) for M in square)
        + tuple(entries(M[:, :, k]) for M in square)
        + tuple(entries(M[:, k, :]) for M in rows)
        + tuple(float(v[k]) for v in vectors)
        for k in range(n)
    ]


def find_vertex_symmetry(
    region: UncertainRegion,
    *,
    state_invariants: Sequence[np.ndarray] = (),
    state_vectors: Sequence[np.ndarray] = (),
    input_vectors: Sequence[np.ndarray] = (),
    rtol: float = 1e-9,
) -> VertexSymmetry:
    """Every ``(S, P)`` that maps the vertices of ``region`` onto themselves and keeps ``S M S^T = M`` for each
    matrix of ``state_invariants`` (e.g. the exogenous bound ``Q``), ``v[perm] = v`` for each ``state_vectors``
    entry (e.g. extents) and ``h[perm] = h`` for each ``input_vectors`` entry (e.g. the headroom).

    Scheduling vertices must be distinct (they carry the gains); otherwise only the identity is returned.
    """
    A, dA, T, B = region.A, region.dA, region.T, region.B
    n, m = A.shape[1], B.shape[2]
    identity = VertexSymmetry(
        (np.eye(n),),
        (np.eye(m),),
        np.arange(A.shape[0])[None],
        np.stack(np.meshgrid(np.arange(T.shape[0]), np.arange(B.shape[0]), indexing="ij"), axis=-1)[None],
    )
    if region.per_vertex:  # a mismatch that turns with the scheduling: no symmetry is sought among its vertices
        return identity
    scale = max(1.0, float(np.max(np.abs(A))), float(np.max(np.abs(dA))), float(np.max(np.abs(T))))
    atol = rtol * scale
    gaps = np.max(np.abs(A[:, None] - A[None]), axis=(-2, -1)) + np.diag(np.full(len(A), np.inf))
    if np.min(gaps) <= atol:
        return identity
    TB = np.einsum("unp,wpm->uwnm", T, B)
    flat_TB = TB.reshape(-1, n, m)
    flat = np.concatenate([np.broadcast_to(dA[:, None], TB.shape[:2] + (n, n)), TB], axis=-1).reshape(-1, n, n + m)
    inv = [np.asarray(M, dtype=float) for M in state_invariants]
    sig = _signatures([A, dA, T, *[M[None] for M in inv]], [flat_TB], state_vectors)
    classes = [[j for j in range(n) if sig[j] == sig[k]] for k in range(n)]
    sizes = [len(c) for c in {tuple(c) for c in classes}]
    if math.prod(math.factorial(k) for k in sizes) * 2**n > MAX_CANDIDATES:
        return identity  # too many candidate permutations to try: solve every vertex instead
    states, inputs, gain_maps, vertex_maps = [], [], [], []
    for perm in itertools.product(*classes):
        if len(set(perm)) != n:
            continue
        Pi = np.eye(n)[list(perm)]
        for signs in itertools.product((1.0, -1.0), repeat=n):
            S = Pi * np.array(signs)[:, None]
            gain_map = _match(S @ A @ S.T, A, atol)
            if gain_map is None or len(set(gain_map.tolist())) != len(A):
                continue
            if _match(S @ dA @ S.T, dA, atol) is None:
                continue
            if any(not np.allclose(S @ M @ S.T, M, rtol=0, atol=atol * 10) for M in inv):
                continue
            moved_dA = np.broadcast_to((S @ dA @ S.T)[:, None], dA.shape[:1] + B.shape[:1] + (n, n))
            for P in _input_maps(S @ TB[0, 0], flat_TB, atol):
                if any(not np.allclose(np.abs(P).T @ v, v) for v in input_vectors):
                    continue
                # (u, w) goes where its own pair (dA_u, T_u B_w) goes
                moved = _match(np.concatenate([moved_dA, S @ TB @ P], axis=-1).reshape(flat.shape), flat, atol)
                if moved is None or len(set(moved.tolist())) != len(moved):
                    continue
                uw = np.stack(np.unravel_index(moved, TB.shape[:2]), axis=-1).reshape(TB.shape[0], TB.shape[1], 2)
                states.append(S)
                inputs.append(P)
                gain_maps.append(gain_map)
                vertex_maps.append(uw)
    if not states:
        return identity
    return VertexSymmetry(tuple(states), tuple(inputs), np.array(gain_maps), np.array(vertex_maps))


def _input_maps(moved: np.ndarray, targets: np.ndarray, atol: float) -> list[np.ndarray]:
    """Signed input permutations ``P`` with ``moved @ P`` equal to one of ``targets`` (``(K, n, m)``)."""
    m = moved.shape[1]
    columns = np.stack([moved.T, -moved.T])  # (sign, column, row)
    # hit[K, k, s, c]: column k of target K is sign s times column c of moved
    hit = np.all(np.abs(targets.transpose(0, 2, 1)[:, :, None, None, :] - columns[None, None]) <= atol, axis=-1)
    found: dict[bytes, np.ndarray] = {}
    for K in np.flatnonzero(np.all(np.any(hit, axis=(2, 3)), axis=1)):
        P = np.zeros((m, m))
        used = np.zeros(m, dtype=bool)
        for k in range(m):
            options = [(c, 1.0 - 2.0 * sgn) for sgn, c in zip(*np.nonzero(hit[K, k]), strict=True) if not used[c]]
            if not options:
                break
            col, sign = options[0]
            P[col, k] = sign
            used[col] = True
        else:
            found.setdefault(P.tobytes(), P)
    return list(found.values())
