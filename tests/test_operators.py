"""Mathematical checks of the MPS operators and the PPE, in float64."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jcmps  # noqa: F401  (enables float64)
from jcmps import kernels, neighbors, ppe
from jcmps import operators as ops
from jcmps.config import SolverOptions
from jcmps.scenes.geometry import block

L0 = 0.01
N_SIDE = 20


# the solve as a step calls it, compiled (op by op, a solve of many CG iterations takes tens of seconds)
jitted_solve = jax.jit(ppe.solve, static_argnums=(3, 5))


def test_float64_enabled():
    assert jnp.zeros(1).dtype == jnp.float64


# ----------------------------------------------------------------------------------------------- helpers


def lattice(n=N_SIDE, jitter=0.0, seed=0):
    pos = block(0.0, 0.0, n, n, L0)
    if jitter:
        pos = pos + np.random.default_rng(seed).uniform(-jitter, jitter, pos.shape) * L0
    return pos


def pairs_for(pos, radius):
    """Pairs from a neighbour list of the given radius (checked for overflow)."""
    pos = jnp.asarray(pos)
    lo = np.asarray(pos).min(axis=1) - L0
    hi = np.asarray(pos).max(axis=1) + L0
    grid = neighbors.make_grid(lo, hi, radius, L0, radius, margin=2.5)
    nl = neighbors.build(pos, jnp.ones(pos.shape[1], bool), grid, radius)
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    return ops.pair_geometry(pos, nl.idx)


def interior(pos, n, margin):
    """Particles at least ``margin`` lattice spacings (in index units) from every edge of an n × n block."""
    ix, iy = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    ix, iy = ix.ravel(), iy.ravel()
    m = int(np.ceil(margin))
    return (ix >= m) & (ix < n - m) & (iy >= m) & (iy < n - m)


def rel_err(got, want):
    got, want = np.asarray(got), np.asarray(want)
    return np.max(np.abs(got - want)) / np.max(np.abs(want))


# ----------------------------------------------------------------------------------------------- constants


@pytest.mark.parametrize(
    "re, n0, lam, count", [(2.1, 6.5397, 1.3884, 12), (3.1, 18.9764, 2.4485, 28)]
)
def test_lattice_constants(re, n0, lam, count):
    c = kernels.lattice_constants(re)
    assert c.n0 == pytest.approx(n0, abs=1e-4)
    assert c.lam == pytest.approx(lam, abs=1e-4)
    assert c.count == count


def test_lattice_constants_match_an_explicit_sum():
    """n0 and λ from an independent double loop over lattice offsets."""
    re = 3.1
    n0 = num = 0.0
    for a in range(-4, 5):
        for b in range(-4, 5):
            r = np.hypot(a, b)
            if 0 < r < re:
                w = re / r - 1
                n0 += w
                num += r * r * w
    c = kernels.lattice_constants(re)
    assert c.n0 == pytest.approx(n0, rel=1e-14)
    assert c.lam == pytest.approx(num / n0, rel=1e-14)


@pytest.mark.parametrize("re", [2.1, 3.1])
def test_lattice_constants_match_the_particle_operators(re):
    """number_density of an interior lattice particle equals n0."""
    pos = lattice(16)
    pairs = pairs_for(pos, re * L0)
    n = np.asarray(ops.number_density(pairs, re * L0))
    inner = interior(pos, 16, re)
    c = kernels.lattice_constants(re)
    np.testing.assert_allclose(n[inner], c.n0, rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(ops.neighbor_count(pairs, re * L0))[inner], c.count)


def test_hl_lattice_scale_makes_hl_exact_for_r_squared():
    re = 3.1
    pos = lattice(16)
    pairs = pairs_for(pos, re * L0)
    c = kernels.lattice_constants(re)
    s = kernels.hl_lattice_scale(re)
    x, y = jnp.asarray(pos)
    lap = np.asarray(ops.laplacian_hl(x**2 + y**2, pairs, re * L0, c.n0, s))
    i = 8 * 16 + 8  # an interior particle
    assert lap[i] == pytest.approx(4.0, rel=1e-10)


# ----------------------------------------------------------------------------------------------- gradient


LINEAR = [(3.0, -2.0, 0.5), (-1.5, 4.0, 10.0), (0.0, 1.0, -3.0)]


@pytest.mark.parametrize("re", [2.1, 3.1])
def test_gc_gradient_is_exact_for_linear_fields_on_a_jittered_lattice(re):
    pos = lattice(N_SIDE, jitter=0.2, seed=1)
    rad = re * L0
    pairs = pairs_for(pos, rad)
    n0 = kernels.lattice_constants(re).n0
    corr, ok = ops.gc_matrix(pairs, rad, n0)
    ok = np.asarray(ok)
    inner = interior(pos, N_SIDE, re + 1)
    assert ok[inner].all(), "the moment matrix must be invertible at interior particles"
    x, y = jnp.asarray(pos)
    for a, b, c0 in LINEAR:
        phi = a * x + b * y + c0
        g = np.asarray(ops.gradient(phi, pairs, rad, n0, form="difference", corr=corr))
        want = np.broadcast_to(np.array([a, b])[:, None], g.shape)
        err = np.abs(g[:, ok] - want[:, ok]).max() / np.hypot(a, b)
        assert err <= 1e-10, f"GC gradient error {err:.2e} for phi = {a} x + {b} y + {c0}"

        # Without the correction the same stencils are visibly wrong (so the check above can fail).
        for form in ("standard", "difference"):
            g0 = np.asarray(ops.gradient(phi, pairs, rad, n0, form=form))
            err0 = np.abs(g0[:, inner] - want[:, inner]).max() / np.hypot(a, b)
            assert err0 > 1e-3, f"uncorrected {form} gradient unexpectedly exact ({err0:.2e})"


def test_gc_matrix_is_identity_times_d_on_a_regular_lattice():
    """On the full lattice Σ w r⊗r/r² = (n0/d) I, so C = d I: GC changes nothing there."""
    re = 3.1
    pos = lattice(16)
    pairs = pairs_for(pos, re * L0)
    n0 = kernels.lattice_constants(re).n0
    corr, ok = ops.gc_matrix(pairs, re * L0, n0)
    inner = interior(pos, 16, re)
    assert np.asarray(ok)[inner].all()
    np.testing.assert_allclose(np.asarray(corr)[inner], np.broadcast_to(2 * np.eye(2), (inner.sum(), 2, 2)),
                               atol=1e-12)


@pytest.mark.parametrize("re", [2.1, 3.1])
@pytest.mark.parametrize("form", ["standard", "symmetric", "difference"])
def test_uncorrected_gradient_is_exact_on_a_regular_lattice(re, form):
    pos = lattice(N_SIDE)
    rad = re * L0
    pairs = pairs_for(pos, rad)
    n0 = kernels.lattice_constants(re).n0
    inner = interior(pos, N_SIDE, re)
    x, y = jnp.asarray(pos)
    for a, b, c0 in LINEAR:
        g = np.asarray(ops.gradient(a * x + b * y + c0, pairs, rad, n0, form=form))
        want = np.broadcast_to(np.array([a, b])[:, None], (2, int(inner.sum())))
        err = np.abs(g[:, inner] - want).max() / np.hypot(a, b)
        assert err <= 1e-6, f"{form} gradient error {err:.2e}"


@pytest.mark.parametrize("re", [2.1, 3.1])
def test_cmps_gradient_vanishes_for_a_linear_field(re):
    """Documents a known flaw: with φ̂ the per-particle neighbourhood minimum, φ_k − φ̂_k is the same for every
    interior particle of a linear field, so the "cmps" form gives a zero gradient (e.g. for hydrostatic p)."""
    pos = lattice(N_SIDE)
    rad = re * L0
    pairs = pairs_for(pos, rad)
    n0 = kernels.lattice_constants(re).n0
    # φ̂ of a neighbour needs that neighbour's own full neighbourhood: two radii from the edge.
    inner = interior(pos, N_SIDE, 2 * re)
    x, y = jnp.asarray(pos)
    for a, b, c0 in LINEAR:
        g = np.asarray(ops.gradient(a * x + b * y + c0, pairs, rad, n0, form="cmps"))
        assert np.abs(g[:, inner]).max() < 1e-9 * np.hypot(a, b)


def test_unknown_gradient_form_is_refused():
    pos = lattice(6)
    pairs = pairs_for(pos, 2.1 * L0)
    with pytest.raises(ValueError):
        ops.gradient(jnp.zeros(36), pairs, 2.1 * L0, 6.5, form="nope")


# ----------------------------------------------------------------------------------------------- HS source


def smooth_velocity(pos, seed):
    """A random smooth (few-mode) velocity field, O(1) m/s, varying over ~0.1 m."""
    rng = np.random.default_rng(seed)
    x, y = np.asarray(pos)
    u = np.zeros_like(x)
    v = np.zeros_like(x)
    for _ in range(4):
        kx, ky = rng.uniform(-40.0, 40.0, 2)
        ph = rng.uniform(0, 2 * np.pi, 2)
        au, av = rng.normal(size=2)
        u += au * np.sin(kx * x + ky * y + ph[0])
        v += av * np.cos(kx * x - ky * y + ph[1])
    u += rng.normal() * 10 * (x - x.mean())  # a divergent part, so Dn/Dt is not small
    v += rng.normal() * 10 * (y - y.mean())
    return jnp.asarray(np.stack([u, v]))


@pytest.mark.parametrize("re", [2.1, 3.1])
def test_hs_source_is_the_time_derivative_of_number_density(re):
    pos = jnp.asarray(lattice(N_SIDE, jitter=0.2, seed=2))
    rad = re * L0
    n_part = pos.shape[1]
    # One list at a slightly larger radius serves both displaced configurations.
    grid = neighbors.make_grid(np.asarray(pos).min(1) - L0, np.asarray(pos).max(1) + L0, 1.1 * rad, L0, 1.1 * rad)
    nl = neighbors.build(pos, jnp.ones(n_part, bool), grid, 1.1 * rad)
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    vel = smooth_velocity(pos, seed=3)
    vmax = float(jnp.max(jnp.abs(vel)))
    eps = 1e-6 * L0 / vmax  # a time step that moves particles by at most 1e-6 l0

    pairs0 = ops.pair_geometry(pos, nl.idx)
    p_plus = ops.pair_geometry(pos + eps * vel, nl.idx)
    p_minus = ops.pair_geometry(pos - eps * vel, nl.idx)
    fd = (ops.number_density(p_plus, rad) - ops.number_density(p_minus, rad)) / (2 * eps)
    hs = ops.dndt_hs(pairs0, vel, rad)

    same = np.all(
        (np.asarray(ops.within(p_plus, rad)) == np.asarray(ops.within(p_minus, rad)))
        & (np.asarray(ops.within(pairs0, rad)) == np.asarray(ops.within(p_plus, rad))),
        axis=1,
    )
    assert same.mean() > 0.9
    hs, fd = np.asarray(hs), np.asarray(fd)
    scale = np.max(np.abs(hs[same]))
    assert scale > 1.0  # a non-trivial source
    err = np.max(np.abs(hs[same] - fd[same])) / scale
    assert err <= 1e-6, f"HS source differs from d n / dt by {err:.2e} (relative)"

    # The same through automatic differentiation: d/dt n(pos + t vel) at t = 0.
    def n_of(t):
        return ops.number_density(ops.pair_geometry(pos + t * vel, nl.idx), rad)

    _, jvp = jax.jvp(n_of, (0.0,), (1.0,))
    np.testing.assert_allclose(np.asarray(jvp), hs, rtol=1e-10, atol=1e-10 * scale)


# ----------------------------------------------------------------------------------------------- Laplacians


QUADRATIC = [(1.0, 0.0, 1.0), (2.0, 0.7, -0.5), (-1.0, 3.0, 0.25)]


@pytest.mark.parametrize("re", [2.1, 3.1])
def test_lattice_normalised_laplacians_are_exact_for_quadratics(re):
    pos = lattice(N_SIDE)
    rad = re * L0
    pairs = pairs_for(pos, rad)
    c = kernels.lattice_constants(re)
    s = kernels.hl_lattice_scale(re)
    inner = interior(pos, N_SIDE, re)
    x, y = jnp.asarray(pos)
    for a, b, cc in QUADRATIC:
        phi = a * x**2 + b * x * y + cc * y**2 + 0.3 * x - 0.2 * y + 1.0
        want = 2 * a + 2 * cc
        std = np.asarray(ops.laplacian_standard(phi, pairs, rad, c.n0, c.lam * L0**2))[inner]
        hl = np.asarray(ops.laplacian_hl(phi, pairs, rad, c.n0, s))[inner]
        scale = max(abs(want), abs(a) + abs(b) + abs(cc))
        assert np.abs(std - want).max() <= 1e-10 * scale, f"standard Laplacian {std[:3]} != {want}"
        assert np.abs(hl - want).max() <= 1e-10 * scale, f"HL Laplacian {hl[:3]} != {want}"


@pytest.mark.parametrize("re", [2.1, 3.1])
def test_laplacians_annihilate_linear_fields(re):
    pos = lattice(N_SIDE)
    rad = re * L0
    pairs = pairs_for(pos, rad)
    c = kernels.lattice_constants(re)
    inner = interior(pos, N_SIDE, re)
    x, y = jnp.asarray(pos)
    phi = 5.0 * x - 3.0 * y + 2.0
    # |φ_ij| ~ 6 · re, times weights ~ 1/l0²: round-off ~ 1e-16 · 6 / l0 per term.
    tol = 1e-9
    assert np.abs(np.asarray(ops.laplacian_standard(phi, pairs, rad, c.n0, c.lam * L0**2))[inner]).max() < tol
    assert np.abs(np.asarray(ops.laplacian_hl(phi, pairs, rad, c.n0, 1.0))[inner]).max() < tol


def test_published_hl_overweights_the_laplacian_in_2d():
    """The published HL (scale 1) over-estimates ∇²|r|² = 4 on the 2D lattice.

    With w = re/r − 1 the HL is (1/n0) Σ 3 re φ_ij / r³. For φ = |r|², φ_ij = r² (+ a term that cancels), so
    HL = 3 re Σ_j 1/r_j / n0 against the exact 2d = 4. In the continuum, n0 → π re² and Σ 1/r → 2π re, giving
    the often-quoted ratio 3/2; on the actual square lattice the sums are discrete and the ratio at re = 3.1 is
    3 · 3.1 · 15.1537 / (18.9764 · 4) = 1.85664 (at re = 2.1: 2.12621). It tends to 3/2 only slowly as re grows.
    """
    re = 3.1
    pos = lattice(16)
    pairs = pairs_for(pos, re * L0)
    c = kernels.lattice_constants(re)
    x, y = jnp.asarray(pos)
    phi = x**2 + y**2
    i = 8 * 16 + 8
    ratio = float(ops.laplacian_hl(phi, pairs, re * L0, c.n0, 1.0)[i]) / 4.0

    # Independent lattice sum.
    off = np.array([(a, b) for a in range(-4, 5) for b in range(-4, 5)], float)
    r = np.hypot(off[:, 0], off[:, 1])
    r = r[(r > 0) & (r < re)]
    expected = 3 * re * np.sum(1 / r) / (np.sum(re / r - 1) * 4)
    assert ratio == pytest.approx(expected, rel=1e-10)
    assert ratio == pytest.approx(1.85664, abs=1e-5)
    assert ratio == pytest.approx(1.0 / kernels.hl_lattice_scale(re), rel=1e-10)
    assert ratio > 1.4  # over-weighted, by more than the continuum 3/2

    # The continuum limit 3/2 is approached for large radii.
    big = 1.0 / kernels.hl_lattice_scale(40.0)
    assert 1.5 < big < 1.56


# ----------------------------------------------------------------------------------------------- PPE


def ppe_system(n=16, jitter=0.15, seed=4, re=3.1, dt=1e-3, with_kappa=True):
    """A small lattice of two densities, Dirichlet (free-surface) rows on top, a few excluded particles."""
    rng = np.random.default_rng(seed)
    pos = lattice(n, jitter=jitter, seed=seed)
    npart = pos.shape[1]
    rad = re * L0
    pairs = pairs_for(pos, rad)
    c = kernels.lattice_constants(re)
    s = kernels.hl_lattice_scale(re)
    ix, iy = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    iy = iy.ravel()
    member = np.ones(npart, bool)
    member[rng.choice(npart, 10, replace=False)] = False  # e.g. dummy particles
    dirichlet = (iy >= n - 2) & member
    rho = np.where(pos[1] > 0.5 * n * L0, 1.2, 1000.0)  # air above water: large density contrast
    kappa = np.where(member, 1.0 / (rho * 340.0**2), 0.0) if with_kappa else np.zeros(npart)
    lap_w = ops.hl_weights(pairs, rad, c.n0, s, jnp.asarray(member))
    source = rng.normal(size=npart) * 10.0
    p_old = rng.uniform(0, 100, npart)
    system = ppe.assemble(
        lap_w, pairs.j, jnp.asarray(member), jnp.asarray(dirichlet), jnp.asarray(rho), jnp.asarray(kappa),
        jnp.asarray(source), jnp.asarray(p_old), dt,
    )
    return dict(system=system, pairs=pairs, lap_w=np.asarray(lap_w), member=member, dirichlet=dirichlet, rho=rho,
                kappa=kappa, source=source, p_old=p_old, dt=dt)


@pytest.fixture(scope="module")
def sysdata():
    return ppe_system()


def dense(system, j):
    n = system.rhs.shape[0]
    mv = jax.vmap(lambda e: ppe.matvec(system, j, e))
    return np.asarray(mv(jnp.eye(n))).T  # column k = Â e_k


def test_ppe_operator_is_symmetric_with_unit_diagonal(sysdata):
    system, j = sysdata["system"], sysdata["pairs"].j
    unknown = np.asarray(system.unknown)
    assert 0 < unknown.sum() < unknown.size
    assert not unknown[sysdata["dirichlet"]].any() and not unknown[~sysdata["member"]].any()
    rng = np.random.default_rng(5)
    n = unknown.size
    for _ in range(5):
        y1 = jnp.asarray(rng.normal(size=n))
        y2 = jnp.asarray(rng.normal(size=n))
        a = float(y1 @ ppe.matvec(system, j, y2))
        b = float(y2 @ ppe.matvec(system, j, y1))
        assert abs(a - b) <= 1e-12 * max(abs(a), 1.0)

    A = dense(system, j)
    np.testing.assert_allclose(A, A.T, atol=1e-14)
    np.testing.assert_allclose(np.diag(A)[unknown], 1.0, atol=1e-14)
    # Rows and columns that are not unknown are identity.
    other = ~unknown
    np.testing.assert_array_equal(A[other][:, other], np.eye(other.sum()))
    assert np.all(A[other][:, unknown] == 0) and np.all(A[unknown][:, other] == 0)
    # Off-diagonal couplings are non-positive (an M-matrix, as a Laplacian should give).
    off = A - np.diag(np.diag(A))
    assert off.max() <= 0.0


def test_slot_major_product_is_the_row_major_product(sysdata):
    """The solver's product (neighbour-slot-major arrays, summed slot by slot) is Â y to rounding, and so is its
    derivative with respect to the coefficients (the implicit gradient of the solve goes through it)."""
    system, j = sysdata["system"], sysdata["pairs"].j
    rng = np.random.default_rng(7)
    y = jnp.asarray(rng.normal(size=system.rhs.shape[0]))
    coef_t, j_t = ppe.slot_major(system, j)
    assert coef_t.shape == j_t.shape == j.shape[::-1]
    ref = np.asarray(ppe.matvec(system, j, y))
    np.testing.assert_allclose(np.asarray(ppe.slot_matvec(coef_t, j_t, y)), ref, rtol=0,
                               atol=1e-14 * np.abs(ref).max())
    w = jnp.asarray(rng.normal(size=y.shape[0]))
    g_rows = jax.grad(lambda c: w @ ppe.matvec(system._replace(coef=c), j, y))(system.coef)
    g_slots = jax.grad(lambda c: w @ ppe.slot_matvec(*ppe.slot_major(system._replace(coef=c), j), y))(system.coef)
    np.testing.assert_allclose(np.asarray(g_slots), np.asarray(g_rows), rtol=1e-14, atol=1e-14)


def test_ppe_operator_is_positive_definite(sysdata):
    system, j = sysdata["system"], sysdata["pairs"].j
    rng = np.random.default_rng(6)
    n = system.rhs.shape[0]
    for _ in range(10):
        x = jnp.asarray(rng.normal(size=n))
        assert float(x @ ppe.matvec(system, j, x)) > 0
    A = dense(system, j)
    ev = np.linalg.eigvalsh(0.5 * (A + A.T))
    assert ev.min() > 0


def test_ppe_operator_without_kappa_is_positive_definite():
    """Incompressible (κ = 0): the Dirichlet rows alone make the operator definite."""
    d = ppe_system(with_kappa=False, seed=8)
    A = dense(d["system"], d["pairs"].j)
    assert np.linalg.eigvalsh(0.5 * (A + A.T)).min() > 0


def unscaled_residual(d, p):
    """b − A p of the unscaled PPE, on the unknown rows, computed independently of ppe.assemble."""
    j = np.asarray(d["pairs"].j)
    rho, member, kappa, dt = d["rho"], d["member"], d["kappa"], d["dt"]
    a = d["lap_w"] * 2.0 / (rho[:, None] + rho[j]) * member[j]
    unknown = member & ~d["dirichlet"] & (a.sum(1) + kappa / dt**2 > 0)
    p = np.where(unknown, p, 0.0)  # Dirichlet p = 0
    lhs = -(a * (p[j] - p[:, None])).sum(1) + kappa * p / dt**2
    b = d["source"] / dt + kappa * d["p_old"] / dt**2
    return (b - lhs)[unknown], b[unknown], unknown


@pytest.mark.parametrize("tol", [1e-8, 1e-11])
def test_ppe_solve_reaches_the_tolerance(sysdata, tol):
    system, j = sysdata["system"], sysdata["pairs"].j
    n = system.rhs.shape[0]
    sol = jitted_solve(system, j, jnp.zeros(n), SolverOptions(method="cg", tol=tol, max_iters=2000, density_tol=0.0))
    assert bool(sol.converged)
    assert float(sol.residual) <= tol
    # The reported residual is the scaled one.
    r = np.asarray(system.rhs - ppe.matvec(system, j, system.sqrt_diag * sol.p))
    assert np.abs(r).max() / np.abs(np.asarray(system.rhs)).max() == pytest.approx(float(sol.residual), rel=1e-3,
                                                                                    abs=1e-15)
    # p solves the unscaled equation; rows are scaled by √D_i, so compare residual/√D against b/√D.
    res, b, unknown = unscaled_residual(sysdata, np.asarray(sol.p))
    np.testing.assert_array_equal(unknown, np.asarray(system.unknown))
    sd = np.asarray(system.sqrt_diag)[unknown]
    assert np.abs(res / sd).max() <= 1.01 * tol * np.abs(b / sd).max()
    p = np.asarray(sol.p)
    assert np.all(p[~unknown] == 0.0)


def test_ppe_gmres_agrees_with_cg(sysdata):
    system, j = sysdata["system"], sysdata["pairs"].j
    n = system.rhs.shape[0]
    guess = jnp.asarray(np.random.default_rng(9).uniform(0, 50, n))
    cg = jitted_solve(system, j, guess, SolverOptions(method="cg", tol=1e-11, density_tol=0.0))
    gm = jitted_solve(system, j, guess, SolverOptions(method="gmres", tol=1e-11, max_iters=5000, density_tol=0.0))
    assert bool(cg.converged) and bool(gm.converged)
    assert float(gm.residual) <= 1e-11
    assert rel_err(gm.p, cg.p) <= 1e-6
    # And both agree with a dense direct solve of the scaled system.
    A = dense(system, j)
    y = np.linalg.solve(A, np.asarray(system.rhs))
    p_direct = np.where(np.asarray(system.unknown), y / np.asarray(system.sqrt_diag), 0.0)
    assert rel_err(cg.p, p_direct) <= 1e-8


# ----------------------------------------------------------------------------------------------- row blocks


def test_map_rows_matches_the_whole_list():
    """ops.map_rows (blocks of rows, the last one padded) gives the whole-list values of per-row operators, and
    the same derivative with respect to the positions."""
    pos = jnp.asarray(lattice(n=14, jitter=0.3, seed=5))
    whole = pairs_for(pos, 3.1 * L0)
    idx = jnp.where(whole.valid, whole.j, pos.shape[1])  # the list as neighbors.build gave it
    rng = np.random.default_rng(6)
    phi = jnp.asarray(rng.standard_normal(pos.shape[1]))
    vel = jnp.asarray(rng.standard_normal(pos.shape))
    some = jnp.asarray(rng.random(pos.shape[1]) < 0.8)
    re_n, re_ppe = 2.1 * L0, 3.1 * L0

    def terms(pairs):
        corr = ops.gc_matrix(pairs, re_n, 6.5, some)[0]
        return {"n": ops.number_density(pairs, re_n, some),
                "div": ops.dndt_hs(pairs, vel, re_ppe, some),
                "lap": ops.laplacian_hl(phi, pairs, re_ppe, 19.0, 0.5, some),
                "grad": ops.gradient(phi, pairs, re_n, 6.5, "standard", some).T,
                "corr": corr,
                "w": ops.hl_weights(pairs, re_ppe, 19.0, 0.5, some)}

    want = terms(ops.pair_geometry(pos, idx))
    for block_rows in (37, 1000):  # several blocks with a padded remainder, one block (run as two)
        got = ops.map_rows(terms, pos, idx, block_rows)
        for key in want:
            np.testing.assert_allclose(got[key], want[key], rtol=1e-13, atol=1e-13 * float(jnp.max(jnp.abs(want[key]))))
    # a subset of rows, as ranges: those rows as the whole list gives them, the others zero
    ranges = ((0, 30), (41, 42), (90, pos.shape[1]))
    chosen = np.zeros(pos.shape[1], bool)
    for a, b in ranges:
        chosen[a:b] = True
    got = ops.map_rows(terms, pos, idx, 37, rows=ranges)
    for key in want:
        scale = 1e-13 * float(jnp.max(jnp.abs(want[key])))
        np.testing.assert_allclose(np.asarray(got[key])[chosen], np.asarray(want[key])[chosen], rtol=1e-13, atol=scale)
        assert not np.any(np.asarray(got[key])[~chosen])

    def loss(p, f):
        return jnp.sum(f(p)["grad"] ** 2) + jnp.sum(f(p)["div"] ** 2)

    grad = jax.jit(jax.grad(loss), static_argnums=1)  # compiled: op by op the two gradients took 13 s
    g_whole = grad(pos, lambda p: terms(ops.pair_geometry(p, idx)))
    g_rows = grad(pos, lambda p: ops.map_rows(terms, p, idx, 64))
    np.testing.assert_allclose(g_rows, g_whole, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(g_whole))))
