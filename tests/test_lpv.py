"""The generic LPV machinery on a toy plant (no robot anywhere in this file).

Toy plant: x' = A(p) x + B(a) u with A(p) = [[0, 1], [p, -0.5]], p in [-1, 1], and
B(a) = [[0, 0], [sin a, cos a]]: B vanishes at the origin of (sin a, cos a), like the robot's.
"""

import itertools
import math

import numpy as np
import pytest

from omnilpv.errors import CertificateError, ConfigError, InfeasibleDesignError
from omnilpv.lpv import (
    Box,
    CirclePartition,
    ConvexPolygon,
    FrozenSamples,
    LMIRegion,
    PolytopicRegion,
    SwitchingPolytopicSystem,
    certify,
    find_region_symmetry,
    synthesize,
)

SIGMA = 0.5


def toy_A(p):
    return np.array([[0.0, 1.0], [p, -0.5]])


def toy_B(s, c):
    return np.array([[0.0, 0.0], [s, c]])


def toy_system(partition):
    box = Box([-1.0], [1.0])
    A = np.array([toy_A(v[0]) for v in box.vertices()])
    regions = [PolytopicRegion(A, np.array([toy_B(*v) for v in sec.polygon.vertices])) for sec in partition.sectors]
    return box, SwitchingPolytopicSystem(tuple(regions))


def toy_samples(box, partition, n=400):
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, n)
    a = rng.uniform(0, 2 * np.pi, n)
    return (
        FrozenSamples(
            region=np.array([partition.region_of(x) for x in a]),
            gamma=box.coordinates(p[:, None]),
            A=np.array([toy_A(x) for x in p]),
            B=np.array([toy_B(np.sin(x), np.cos(x)) for x in a]),
        ),
        p,
        a,
    )


# -- polytopes ------------------------------------------------------------------


def test_box_vertices_follow_itertools_product_order():
    box = Box([0, 10, 100], [1, 11, 101])
    expected = np.array(list(itertools.product([0, 1], [10, 11], [100, 101])), dtype=float)
    np.testing.assert_array_equal(box.vertices(), expected)


def test_multilinear_coordinates_reproduce_multi_affine_functions(rng):
    box = Box([-2, 0, 1], [1, 3, 5])
    V = box.vertices()
    f = lambda x: 1 + 2 * x[..., 0] - x[..., 1] + 0.5 * x[..., 0] * x[..., 2] + x[..., 0] * x[..., 1] * x[..., 2]  # noqa: E731
    for _ in range(100):
        p = box.lower + rng.uniform(size=3) * (box.upper - box.lower)
        g = box.coordinates(p)
        assert np.all(g >= 0) and g.sum() == pytest.approx(1)
        np.testing.assert_allclose(g @ V, p, atol=1e-12)
        assert g @ f(V) == pytest.approx(f(p))


def test_coordinates_clip_outside_the_box():
    box = Box([0.0], [1.0])
    np.testing.assert_allclose(box.coordinates(np.array([2.0])), [0.0, 1.0])
    np.testing.assert_allclose(box.coordinates(np.array([2.0]), clip=False), [-1.0, 2.0])


def test_bad_boxes_are_refused():
    with pytest.raises(ConfigError):
        Box([1.0], [1.0])
    with pytest.raises(ConfigError):
        Box([0.0, 0.0], [1.0])


def test_polygon_contains():
    tri = ConvexPolygon(np.array([[0, 1], [1, 1], [1, 0]]))
    assert tri.contains(np.array([0.9, 0.9]))
    assert tri.contains(np.array([0.5, 0.5]))  # on the chord
    assert not tri.contains(np.array([0.2, 0.2]))
    assert not tri.contains(np.zeros(2))


# -- partitions -------------------------------------------------------------------


def test_quadrants_are_the_papers_triangles():
    part = CirclePartition.sectors_of(4)
    first = part.sectors[0].polygon.vertices  # theta in [0, pi/2): sin >= 0, cos >= 0
    np.testing.assert_allclose(first, [[0, 1], [1, 1], [1, 0]], atol=1e-12)
    for sec in part.sectors:
        assert not sec.polygon.contains(np.zeros(2))
        corners = np.abs(sec.polygon.vertices[1])
        np.testing.assert_allclose(corners, [1, 1], atol=1e-12)
    assert part.covers_circle()


@pytest.mark.parametrize("n", [3, 5, 8, 16, 32])
def test_sector_partitions_hold_their_arcs_and_exclude_the_origin(n):
    part = CirclePartition.sectors_of(n, offset=0.1)
    assert part.n_regions == n and part.covers_circle()
    assert all(not s.polygon.contains(np.zeros(2)) for s in part.sectors)


def test_region_of_switches_at_k_pi_over_2():
    part = CirclePartition.sectors_of(4)
    assert [
        part.region_of(a)
        for a in (0.0, np.pi / 2 - 1e-9, np.pi / 2, np.pi, 3 * np.pi / 2, 2 * np.pi - 1e-12, 2 * np.pi, -0.1)
    ] == [0, 0, 1, 2, 3, 3, 0, 3]


def test_vectorised_region_lookup_equals_the_scalar_one(rng):
    for part in (CirclePartition.sectors_of(4), CirclePartition.sectors_of(7, offset=0.3), CirclePartition.single()):
        angles = np.concatenate([rng.uniform(-20, 20, 500), np.arange(-8, 9) * np.pi / 2])
        np.testing.assert_array_equal(part.regions_of(angles), [part.region_of(a) for a in angles])


def test_single_polytope_contains_the_origin():
    assert CirclePartition.single().sectors[0].polygon.contains(np.zeros(2))


def test_too_few_sectors_are_refused():
    with pytest.raises(ConfigError, match=">= 3"):
        CirclePartition.sectors_of(2)


# -- LMI regions ------------------------------------------------------------------


def test_lmi_regions_membership():
    assert LMIRegion.halfplane(0.1).contains(-0.2 + 5j)
    assert not LMIRegion.halfplane(0.1).contains(-0.05)
    disk = LMIRegion.disk(center=-2.0, radius=1.0)
    assert disk.contains(-2.5 + 0.5j) and not disk.contains(-0.5)
    cone = LMIRegion.sector(np.pi / 4)
    assert cone.contains(-1 + 0.5j) and not cone.contains(-1 + 2j)
    both = LMIRegion.halfplane(1.0).intersect(disk)
    assert both.contains(-2.0) and not both.contains(-1.0 + 0.0j + 0.1)


def test_region_block_of_the_halfplane_is_the_shifted_lyapunov_matrix(rng):
    X = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
    X = X @ X.T  # noqa: E702
    M = rng.normal(size=(3, 3))
    np.testing.assert_allclose(LMIRegion.halfplane(0.3).block(X, M), 0.6 * X + M + M.T)


# -- synthesis and certificate ------------------------------------------------------


@pytest.fixture(scope="module")
def toy_design():
    part = CirclePartition.sectors_of(4)
    box, system = toy_system(part)
    sol = synthesize(system, LMIRegion.halfplane(SIGMA))
    return part, box, system, sol


def test_switching_design_is_certified_and_places_the_poles(toy_design):
    part, box, system, sol = toy_design
    samples, p, a = toy_samples(box, part)
    cert = certify(system, LMIRegion.halfplane(SIGMA), sol.X, sol.gains, samples=samples)
    assert cert.passed and cert.max_eig_region_lmi < 0 and cert.min_eig_X > 0
    # independent of the certificate: frozen closed loops at random points
    for pk, ak in zip(p, a, strict=False):
        r = part.region_of(ak)
        K = np.tensordot(box.coordinates(np.array([pk])), sol.gains[r], axes=1)
        eig = np.linalg.eigvals(toy_A(pk) + toy_B(np.sin(ak), np.cos(ak)) @ K)
        assert eig.real.max() < -SIGMA


def test_single_polytope_is_infeasible():
    _, system = toy_system(CirclePartition.single())
    with pytest.raises(InfeasibleDesignError):
        synthesize(system, LMIRegion.halfplane(SIGMA), objective="feasibility")


@pytest.mark.parametrize("objective", ["guaranteed_cost", "min_gain", "feasibility"])
def test_direct_clarabel_form_agrees_with_cvxpy(objective):
    part = CirclePartition.sectors_of(4)
    _, system = toy_system(part)
    a = synthesize(system, LMIRegion.halfplane(SIGMA), objective=objective, formulation="clarabel")
    b = synthesize(system, LMIRegion.halfplane(SIGMA), objective=objective, formulation="cvxpy")
    for sol in (a, b):
        certify(system, LMIRegion.halfplane(SIGMA), sol.X, sol.gains)
    if objective == "guaranteed_cost":
        assert np.trace(np.linalg.inv(a.X)) == pytest.approx(np.trace(np.linalg.inv(b.X)), rel=1e-4)
    if objective == "min_gain":
        # the optimal kappa is unique: ||K_i X^{1/2}|| agrees
        def kappa(sol):
            L = np.linalg.cholesky(sol.X)
            return max(np.linalg.norm(K @ L, 2) for g in sol.gains for K in g)

        assert kappa(a) == pytest.approx(kappa(b), rel=1e-4)


def test_certificate_rejects_tampered_gains(toy_design):
    part, box, system, sol = toy_design
    tampered = [g.copy() for g in sol.gains]
    tampered[2][1] *= -1.0  # one vertex gain with its sign flipped
    with pytest.raises(CertificateError, match="refused"):
        certify(system, LMIRegion.halfplane(SIGMA), sol.X, tampered)
    cert = certify(system, LMIRegion.halfplane(SIGMA), sol.X, tampered, raise_on_failure=False)
    assert not cert.passed and cert.max_eig_region_lmi > 0


def test_certificate_rejects_an_indefinite_X(toy_design):
    part, box, system, sol = toy_design
    with pytest.raises(CertificateError, match="certificate failed"):
        certify(system, LMIRegion.halfplane(SIGMA), -sol.X, sol.gains)


def test_a_certificate_without_samples_reports_no_sampled_margins(toy_design):
    part, box, system, sol = toy_design
    cert = certify(system, LMIRegion.halfplane(SIGMA), sol.X, sol.gains)
    assert cert.n_samples == 0 and cert.passed
    for name in ("max_sampled_pole_margin", "max_sampled_real_part", "max_sampled_lyapunov", "max_sampled_abs_eig"):
        assert np.isnan(getattr(cert, name)), name


def test_certificate_names_non_finite_numbers(toy_design):
    part, box, system, sol = toy_design
    X = sol.X.copy()
    X[0, 1] = X[1, 0] = np.nan
    with pytest.raises(CertificateError, match="^certify: X has non-finite entries$"):
        certify(system, LMIRegion.halfplane(SIGMA), X, sol.gains)
    gains = [g.copy() for g in sol.gains]
    gains[-1][0, 0, 0] = np.inf
    with pytest.raises(CertificateError, match="^certify: a gain has non-finite entries$"):
        certify(system, LMIRegion.halfplane(SIGMA), sol.X, gains)


def test_synthesis_options_are_validated(toy_design):
    _, _, system, _ = toy_design
    with pytest.raises(ConfigError, match="objective"):
        synthesize(system, LMIRegion.halfplane(SIGMA), objective="fastest")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="margin"):
        synthesize(system, LMIRegion.halfplane(SIGMA), margin=-1.0)
    with pytest.raises(ConfigError, match="state_weight"):
        synthesize(system, LMIRegion.halfplane(SIGMA), state_weight=-np.eye(2))


def test_block_stack_equals_block_for_every_region(rng):
    X = rng.normal(size=(3, 3))
    X = X @ X.T + np.eye(3)  # noqa: E702
    M = rng.normal(size=(5, 3, 3))
    for region in (
        LMIRegion.halfplane(0.2),
        LMIRegion.disk(center=-1.0, radius=2.0),
        LMIRegion.sector(0.7),
        LMIRegion.halfplane(0.1).intersect(LMIRegion.sector(1.0)),
    ):
        stack = region.block_stack(X, M)
        for k in range(5):
            np.testing.assert_allclose(stack[k], region.block(X, M[k]), atol=1e-14)


def test_stability_lmi_is_dropped_only_when_implied():
    from omnilpv.lpv.problem import implies_stability

    assert implies_stability(LMIRegion.halfplane(0.1)) and implies_stability(LMIRegion.halfplane(0.0))
    assert not implies_stability(LMIRegion.halfplane(-0.5))  # Re z < 0.5 allows unstable poles
    assert not implies_stability(LMIRegion.disk(center=-1.0, radius=0.5))


def test_gain_bound_is_met():
    part = CirclePartition.sectors_of(4)
    _, system = toy_system(part)
    sol = synthesize(system, LMIRegion.halfplane(SIGMA), objective="feasibility", gain_bound=8.0)
    assert sol.gain_bound <= 8.0 + 1e-6
    with pytest.raises(ConfigError, match="gain_bound"):
        synthesize(system, LMIRegion.halfplane(SIGMA), gain_bound=8.0)  # guaranteed_cost has no X >= I


def test_decay_rate_family_matches_fresh_builds_and_bisects():
    from omnilpv.lpv import DecayRateFamily

    part = CirclePartition.sectors_of(4)
    _, system = toy_system(part)
    family = DecayRateFamily(system, objective="min_gain")
    for sigma in (0.2, 0.7):
        reused = family.solve(sigma)
        fresh = synthesize(system, LMIRegion.halfplane(sigma), objective="min_gain")
        assert reused.gain_bound == pytest.approx(fresh.gain_bound, rel=1e-4)
    bounded = DecayRateFamily(system, objective="feasibility", gain_bound=5.0)
    best, sol = bounded.max_sigma(upper=50.0, tol=1e-3)
    certify(system, LMIRegion.halfplane(best), sol.X, sol.gains)
    assert 0 < best < 50.0
    with pytest.raises(InfeasibleDesignError):
        bounded.solve(best + 0.05)


# -- region symmetry ----------------------------------------------------------------


def test_quarter_turn_of_the_toy_plant_is_a_signed_input_permutation():
    # B(a + pi/2) = [[0, 0], [cos a, -sin a]] = B(a) @ [[0, -1], [1, 0]]: the regions of a
    # 4-sector partition repeat region 0 with the inputs swapped and one negated.
    part = CirclePartition.sectors_of(4)
    _, system = toy_system(part)
    sym = find_region_symmetry(system)
    assert sym.representatives == (0,) and not sym.is_trivial
    quarter = np.array([[0.0, -1.0], [1.0, 0.0]])
    for r, (src, P) in enumerate(zip(sym.source, sym.transforms, strict=False)):
        assert src == 0
        np.testing.assert_array_equal(P, np.linalg.matrix_power(quarter, r))
        np.testing.assert_allclose(system.regions[r].B, system.regions[0].B @ P, atol=1e-15)


def test_a_region_that_is_no_copy_stays_a_representative():
    part = CirclePartition.sectors_of(4)
    _, system = toy_system(part)
    regions = list(system.regions)
    regions[2] = PolytopicRegion(regions[2].A, 1.01 * regions[2].B)
    sym = find_region_symmetry(SwitchingPolytopicSystem(tuple(regions)))
    assert sym.representatives == (0, 2)
    assert sym.source == (0, 0, 2, 0)


@pytest.mark.parametrize("objective", ["guaranteed_cost", "min_gain"])
def test_solving_one_representative_gives_the_optimum_of_the_whole_problem(objective):
    part = CirclePartition.sectors_of(4)
    _, system = toy_system(part)
    region = LMIRegion.halfplane(SIGMA)
    reduced = synthesize(system, region, objective=objective)
    full = synthesize(system, region, objective=objective, use_symmetry=False)
    assert (reduced.solved_regions, full.solved_regions) == (1, 4)
    for sol in (reduced, full):
        certify(system, region, sol.X, sol.gains)  # every region's LMIs, not only the solved one
    if objective == "guaranteed_cost":
        assert np.trace(np.linalg.inv(reduced.X)) == pytest.approx(np.trace(np.linalg.inv(full.X)), rel=1e-4)
    else:

        def kappa(sol):
            L = np.linalg.cholesky(sol.X)
            return max(np.linalg.norm(K @ L, 2) for g in sol.gains for K in g)

        assert kappa(reduced) == pytest.approx(kappa(full), rel=1e-4)
    # the copies' gains act through their own B exactly as region 0's through its B
    for reg, K_r in zip(system.regions, reduced.gains, strict=False):
        for B_r, B_0 in zip(reg.B, system.regions[0].B, strict=False):
            np.testing.assert_allclose(B_r @ K_r, B_0 @ reduced.gains[0], atol=1e-12)


def test_an_input_weight_the_relabelling_changes_turns_the_reduction_off():
    part = CirclePartition.sectors_of(4)
    _, system = toy_system(part)
    sol = synthesize(system, LMIRegion.halfplane(SIGMA), input_weight=np.diag([1.0, 4.0]))
    assert sol.solved_regions == 4
    assert synthesize(system, LMIRegion.halfplane(SIGMA), input_weight=np.eye(2)).solved_regions == 1
    # objectives that do not see R keep the reduction
    assert (
        synthesize(
            system, LMIRegion.halfplane(SIGMA), objective="min_gain", input_weight=np.diag([1.0, 4.0])
        ).solved_regions
        == 1
    )


@pytest.mark.parametrize("zeta", [0.25, 0.5])
def test_max_sigma_of_an_unactuated_oscillator_is_its_damping_and_certified(zeta):
    """x'' + 2 zeta x' + x = 0 has poles -zeta +- j sqrt(1 - zeta^2): no input can move them, so the largest
    decay rate is exactly zeta. Near it the solver fails numerically or returns boundary iterates; the
    bisection must count only what ``certify`` accepts, so it ends just below zeta, never above."""
    from omnilpv.lpv import DecayRateFamily

    A = np.array([[[0.0, 1.0], [-1.0, -2.0 * zeta]]])
    system = SwitchingPolytopicSystem((PolytopicRegion(A, np.zeros((1, 2, 1))),))
    best, sol = DecayRateFamily(system, objective="feasibility", gain_bound=1.0).max_sigma(upper=1.0, tol=1e-3)
    assert zeta - 2e-3 <= best <= zeta
    assert certify(system, LMIRegion.halfplane(best), sol.X, sol.gains).passed


# -- symmetries inside a region, and the invariant-set LMIs written once per orbit -------------------------


def twin_oscillators():
    """Two damped oscillators (states x1, v1, x2, v2), stiffness k1, k2 in [0.5, 1.5] scheduled, each damping
    uncertain by +-0.1 and each input gain by +-10 %, inputs coupled by b in {0, 0.2}: swapping the oscillators
    and the inputs maps the vertex set onto itself."""
    from omnilpv.lpv import UncertainRegion, UncertainSwitchingSystem

    def block(k1, k2, d1=0.0, d2=0.0):
        A = np.zeros((4, 4))
        A[0, 1] = A[2, 3] = 1.0
        A[1, 0], A[1, 1], A[3, 2], A[3, 3] = -k1, d1, -k2, d2
        return A

    A = np.array([block(k1, k2, -0.5, -0.5) for k1, k2 in itertools.product((0.5, 1.5), repeat=2)])
    B = np.array([[[0, 0], [1, b], [0, 0], [b, 1]] for b in (0.0, 0.2)], dtype=float)
    corners = list(itertools.product((-0.1, 0.1), (-0.1, 0.1), (0.9, 1.1), (0.9, 1.1)))
    dA = np.array([block(0, 0, d1, d2) for d1, d2, _, _ in corners])
    T = np.array([np.diag([1.0, t1, 1.0, t2]) for _, _, t1, t2 in corners])
    return UncertainSwitchingSystem((UncertainRegion(A, B, dA, T),))


def test_the_twin_oscillators_swap_is_found_and_every_element_maps_vertices_onto_vertices():
    from omnilpv.lpv.robust.vertex_symmetry import find_vertex_symmetry

    reg = twin_oscillators().regions[0]
    Q = np.diag([0.0, 1.0, 0.0, 1.0])
    group = find_vertex_symmetry(reg, state_invariants=[Q], input_vectors=[np.ones(2)])
    swap = np.eye(4)[[2, 3, 0, 1]]
    assert any(np.array_equal(S, swap) for S in group.states)  # the swap itself
    for S, P, gain_map, vertex_map in zip(group.states, group.inputs, group.gain_map, group.vertex_map, strict=True):
        assert np.allclose(S @ Q @ S.T, Q)
        for i, u, w in itertools.product(range(4), range(16), range(2)):
            uu, ww = vertex_map[u, w]
            assert np.allclose(S @ (reg.A[i] + reg.dA[u]) @ S.T, reg.A[gain_map[i]] + reg.dA[uu])
            assert np.allclose(S @ reg.T[u] @ reg.B[w] @ P, reg.T[uu] @ reg.B[ww])
    orbits = group.vertex_orbits()
    assert sum(size for _, size in orbits) == 4 * 16 * 2  # every vertex in exactly one orbit
    assert len(orbits) < 4 * 16 * 2
    # a bound that the swap does not keep leaves only the identity and the sign flip
    lopsided = find_vertex_symmetry(reg, state_invariants=[np.diag([0.0, 1.0, 0.0, 2.0])])
    assert all(np.allclose(np.abs(S), np.eye(4)) for S in lopsided.states)


@pytest.mark.parametrize("alpha", [0.5, 1.0])
def test_the_invariant_set_written_once_per_orbit_has_the_full_optimum_and_holds_at_every_vertex(alpha):
    from omnilpv.lpv import synthesize_invariant_set, vertex_closed_loops

    system = twin_oscillators()
    Q = np.diag([0.0, 0.04, 0.0, 0.04])
    found = {
        flag: synthesize_invariant_set(
            system, alpha=alpha, headroom=np.full(2, 5.0), disturbance_bound=Q, vertex_symmetry=flag
        )
        for flag in (True, False)
    }
    (reduced, gamma), (_, gamma_full) = found[True], found[False]
    assert gamma == pytest.approx(gamma_full, rel=1e-6)  # the same optimum: the orbits lose nothing
    # every vertex, not only the orbit representatives, in NumPy: He(A_cl X) + alpha X + nu Q <= 0
    nu = 1.0 / (alpha * gamma)
    closed = vertex_closed_loops(system.regions[0], reduced.gains[0]).reshape(-1, 4, 4)
    M = closed @ reduced.X
    worst = np.max(np.linalg.eigvalsh(M + np.swapaxes(M, -1, -2) + alpha * reduced.X + nu * Q))
    assert worst <= 1e-7 * np.max(np.abs(reduced.X))


def test_the_zoh_blocks_give_van_loans_exponential_for_repeated_and_colliding_plants():
    from omnilpv.lpv.sampled import expm_stack, zoh_closed_loops

    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 3, 3))
    A = A[[0, 1, 2, 0, 3, 4, 1, 5]]  # repeated plants, as a vertex stack repeats them over inputs
    # two plants whose weighted entry sums agree (weights 1 + k/9 over the flat entries): still told apart
    A[6], A[7] = 0.0, 0.0
    A[7, 1, 0] = 1.5
    A[6, 0, 0] = 1.5 * (1.0 + 3.0 / 9.0)
    BK = rng.normal(size=(8, 3, 3))
    for h in (1e-3, 0.1, 2.0):  # 2.0: several squarings
        F = np.zeros((8, 6, 6))
        F[:, :3, :3], F[:, :3, 3:] = A, BK
        E = expm_stack(F * h)
        reference = E[:, :3, :3] + E[:, :3, 3:]
        assert np.allclose(zoh_closed_loops(A, BK, h), reference, rtol=0, atol=1e-12 * np.max(np.abs(reference)))


def test_the_symmetry_search_gives_up_on_too_many_lookalike_states():
    from omnilpv.lpv import UncertainRegion
    from omnilpv.lpv.robust.vertex_symmetry import MAX_CANDIDATES, find_vertex_symmetry

    n = 8  # 8! orders of 8 identical states, times 2^8 signs: far above the limit
    assert math.factorial(n) * 2**n > MAX_CANDIDATES
    reg = UncertainRegion(
        np.array([-1.0 * np.eye(n), -2.0 * np.eye(n)]), np.eye(n)[None], np.zeros((1, n, n)), np.eye(n)[None]
    )
    group = find_vertex_symmetry(reg)
    assert group.order == 1 and len(group.vertex_orbits()) == 2
