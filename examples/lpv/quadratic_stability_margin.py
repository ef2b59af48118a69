"""The quadratic stability margin and decay rate of an oscillator with a varying stiffness, in closed form.

A damped oscillator whose stiffness varies by ``theta`` around one,

    ``x'' + 2 zeta x' + (1 + theta) x = 0``,   ``|theta| <= k``,

is the polytope ``A(theta) = A0 + theta E`` with two vertices ``A0 -+ k E`` (``A0 = [[0, 1], [-1, -2 zeta]]``,
``E = [[0, 0], [-1, 0]]``). With no input (``B = 0``) the LMIs of the package ask for one ``X > 0``
with ``A_i X + X A_i^T + 2 sigma X < 0`` at both vertices: the *quadratic stability* of the
polytope with decay rate ``sigma``, which covers ``theta`` varying arbitrarily fast. Both the
largest ``k`` (at ``sigma = 0``) and the largest ``sigma`` (at a given ``k``) have closed forms.

**Derivation.** ``E = -b c`` with ``b = [0, 1]^T``, ``c = [1, 0]``, so the polytope is the norm-bound
differential inclusion ``x' = A0 x + b p``, ``|p| <= k |c x|`` (``p = -theta c x``; for one scalar
the two sets are the same). By the S-procedure (lossless for one constraint) and the
Kalman-Yakubovich-Popov lemma, ``A0 + sigma I`` with this inclusion is quadratically stable
exactly when ``A0 + sigma I`` is Hurwitz and ``k ||G_sigma||_inf < 1``,
``G_sigma(s) = c (s I - A0 - sigma I)^-1 b`` (Boyd, El Ghaoui, Feron, Balakrishnan, *Linear Matrix
Inequalities in System and Control Theory*, SIAM 1994, chapter 5; for real uncertainty, Khargonekar,
Petersen, Zhou, IEEE TAC 35(3), 1990). ``G_sigma`` has the poles of ``A0`` shifted by ``sigma``,
``-a -+ j b`` with ``a = zeta - sigma`` and ``b = sqrt(1 - zeta^2)`` (for ``zeta < 1``), so
``|G_sigma(j w)|^-2 = (a^2 + b^2 - w^2)^2 + 4 a^2 w^2``, smallest at ``w^2 = b^2 - a^2`` when ``a < b``:

    ``1 / ||G_sigma||_inf = 2 a b``  if ``a < b``,   ``a^2 + b^2``  otherwise.

Hence, at ``sigma = 0``, the **quadratic stability margin**

    ``k* = 2 zeta sqrt(1 - zeta^2)``  for ``zeta < 1 / sqrt(2)``,   ``k* = 1`` otherwise,

and, for ``k < 2 b^2``, the **quadratic decay rate** ``sigma*(k) = zeta - k / (2 sqrt(1 - zeta^2))``
(the root of ``2 a b = k``; with ``k = k* / 2`` and ``zeta < 1/sqrt(2)``, ``sigma* = zeta / 2``).

**Constant theta.** A stiffness that is unknown but constant keeps the oscillator stable for
every ``theta > -1`` (Routh-Hurwitz on ``s^2 + 2 zeta s + 1 + theta``): the frozen margin is one,
and quadratic stability is conservative for it when ``zeta < 1/sqrt(2)``. The parameter-dependent
condition of :func:`~omnilpv.lpv.synthesize_robust` (``lyapunov="parameter"``: one Lyapunov
matrix per vertex, Apkarian-Tuan-Bernussou's extended LMI) proves a margin between the two;
it contains the common condition (for a small enough slack ``eps``), and stays below one, since
at ``theta = -1`` the vertex has an eigenvalue at zero.

The script computes ``k*`` twice (:func:`~omnilpv.lpv.robust_max_scale`, a bisection on a problem
built once, and a bisection of :func:`~omnilpv.lpv.synthesize` re-checked by
:func:`~omnilpv.lpv.certify`), ``sigma*(k*/2)`` with :func:`~omnilpv.lpv.robust_max_sigma`, and both
a second way, with no LMI: ``||G_sigma||_inf`` on a frequency grid in NumPy.

Run: ``.venv/bin/python examples/lpv/quadratic_stability_margin.py``
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from omnilpv.errors import InfeasibleDesignError, SolverError
from omnilpv.lpv import (
    LMIRegion,
    PolytopicRegion,
    SwitchingPolytopicSystem,
    UncertainRegion,
    UncertainSwitchingSystem,
    certify,
    certify_robust,
    robust_max_scale,
    robust_max_sigma,
    scale_uncertainty,
    synthesize,
    synthesize_robust,
)

E = np.array([[0.0, 0.0], [-1.0, 0.0]])
NO_INPUT = np.zeros((1, 2, 1))  # B = 0: the LMIs then analyse the autonomous polytope


def oscillator(zeta: float) -> np.ndarray:
    return np.array([[0.0, 1.0], [-1.0, -2.0 * zeta]])


def closed_form_margin(zeta: float) -> float:
    """``k* = 1 / ||G_0||_inf`` (module docstring)."""
    return 2.0 * zeta * math.sqrt(1.0 - zeta**2) if zeta < 1.0 / math.sqrt(2.0) else 1.0


def closed_form_decay_rate(zeta: float, k: float) -> float:
    """``sigma*(k) = zeta - k / (2 sqrt(1 - zeta^2))``, valid for ``k < 2 (1 - zeta^2)`` (module docstring)."""
    b = math.sqrt(1.0 - zeta**2)
    if not k < 2.0 * b**2:
        raise ValueError(f"the closed form needs k < 2 (1 - zeta^2) = {2 * b**2:g}, got {k!r}")
    return zeta - k / (2.0 * b)


def grid_hinf_norm(zeta: float, sigma: float = 0.0, *, points: int = 200_001) -> float:
    """``max |G_sigma(j w)|`` on a grid of ``w`` in ``[0, 10]`` (``G_sigma(s) = G(s - sigma)``), no LMI involved."""
    s = 1j * np.linspace(0.0, 10.0, points) - sigma
    return float(np.max(np.abs(1.0 / (s**2 + 2.0 * zeta * s + 1.0))))


def grid_decay_rate(zeta: float, k: float, *, tol: float = 1e-6) -> float:
    """Largest ``sigma < zeta`` with ``k max |G_sigma(j w)| < 1`` on the grid, by bisection."""
    lo, hi = 0.0, zeta
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if k * grid_hinf_norm(zeta, mid) < 1.0 else (lo, mid)
    return lo


def uncertain_oscillator(zeta: float, k: float) -> UncertainSwitchingSystem:
    """``A0`` with the uncertainty vertices ``-+ k E`` (``T = I``: no input to perturb)."""
    return UncertainSwitchingSystem(
        (
            UncertainRegion(
                oscillator(zeta)[None], NO_INPUT, np.array([-k * E, k * E]), np.array([np.eye(2), np.eye(2)])
            ),
        )
    )


def quadratically_stable(zeta: float, k: float) -> bool:
    """One ``X`` for both vertices ``A0 -+ k E`` (varying ``theta``), re-checked by :func:`certify`.

    Near the margin the LMIs are nearly singular; a solver that stops there (or returns an ``X``
    that the independent check refuses) proves nothing, so it counts as "not proven".
    """
    A0 = oscillator(zeta)
    system = SwitchingPolytopicSystem((PolytopicRegion(np.array([A0 - k * E, A0 + k * E]), NO_INPUT),))
    region = LMIRegion.halfplane(0.0)
    try:
        design = synthesize(system, region, objective="min_gain")
    except (InfeasibleDesignError, SolverError):
        return False
    return certify(system, region, design.X, design.gains, raise_on_failure=False).passed


def parameter_dependent_stable(zeta: float, k: float) -> bool:
    """One Lyapunov matrix per vertex (constant ``theta``), re-checked by :func:`certify_robust`."""
    system = uncertain_oscillator(zeta, k)
    region = LMIRegion.halfplane(0.0)
    try:
        design = synthesize_robust(system, region, lyapunov="parameter")
    except (InfeasibleDesignError, SolverError):
        return False
    return certify_robust(
        system, region, design.X, design.gains, G=design.G, eps=design.eps, raise_on_failure=False
    ).passed


def bisect(feasible: Callable[[float], bool], *, upper: float = 1.0, tol: float = 1e-4) -> float:
    """Largest ``k`` in ``[0, upper]`` with ``feasible(k)``, to ``tol`` (feasibility is monotone in ``k``)."""
    lo, hi = 0.0, upper
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return lo


def main(*, zetas: tuple[float, ...] = (0.1, 0.25, 0.5, 0.8), verbose: bool = True) -> dict:
    rows = []
    for zeta in zetas:
        k_star = closed_form_margin(zeta)
        # the uncertainty box |theta| <= 1 (the frozen margin) scaled by s: the largest s is k*. The
        # bisections trust the solver's word; certify_robust re-checks what they return from its numbers.
        box, stable = uncertain_oscillator(zeta, 1.0), LMIRegion.halfplane(0.0)
        scale, found = robust_max_scale(box, stable, tol=1e-4)
        scale_cert = certify_robust(scale_uncertainty(box, scale), stable, found.X, found.gains, raise_on_failure=False)
        half = uncertain_oscillator(zeta, 0.5 * k_star)
        sigma_lmi, found = robust_max_sigma(half, upper=1.0, tol=1e-5)
        sigma_cert = certify_robust(half, LMIRegion.halfplane(sigma_lmi), found.X, found.gains, raise_on_failure=False)
        rows.append(
            {
                "zeta": zeta,
                "closed_form": k_star,
                "frequency_grid": 1.0 / grid_hinf_norm(zeta),
                "max_scale_lmi": scale,
                "max_scale_certified": scale_cert.passed,
                "quadratic_lmi": bisect(lambda k, zeta=zeta: quadratically_stable(zeta, k)),
                "parameter_lmi": bisect(lambda k, zeta=zeta: parameter_dependent_stable(zeta, k)),
                "decay_closed_form": closed_form_decay_rate(zeta, 0.5 * k_star),
                "decay_grid": grid_decay_rate(zeta, 0.5 * k_star),
                "decay_lmi": sigma_lmi,
                "decay_certified": sigma_cert.decay_rate,
            }
        )
    if verbose:
        print("stiffness 1 + theta(t), |theta| <= k: largest k proven (frozen theta: 1)")
        print(" zeta  closed form  1/||G||_inf grid  robust_max_scale  synthesize+certify  X(theta), constant theta")
        for r in rows:
            # robust_max_scale keeps only points that certify_robust accepts; a "*" would mean it did not
            flag = " " if r["max_scale_certified"] else "*"
            print(
                f" {r['zeta']:4.2f}  {r['closed_form']:11.5f}  {r['frequency_grid']:16.5f}  "
                f"{r['max_scale_lmi']:15.5f}{flag}  {r['quadratic_lmi']:18.5f}  {r['parameter_lmi']:10.5f}"
            )
        if not all(r["max_scale_certified"] for r in rows):
            print(" (* the solver said feasible, certify_robust refuses its X: not a proof)")
        print("largest quadratic decay rate at k = k*/2")
        print(" zeta  zeta - k/(2 sqrt(1-zeta^2))   grid     robust_max_sigma  certified by its X")
        for r in rows:
            print(
                f" {r['zeta']:4.2f}  {r['decay_closed_form']:27.5f}  {r['decay_grid']:.5f}  "
                f"{r['decay_lmi']:16.5f}  {r['decay_certified']:.5f}"
            )
    return {"rows": rows}


if __name__ == "__main__":
    main()
