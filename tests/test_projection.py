"""The exact projection (``jcmps.projection``): G = −M⁻¹ D^T, A = D W D^T symmetric positive definite, and the
projected velocity meets the divergence target to the solver tolerance."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcmps import neighbors, operators as ops, projection as proj
from jcmps.config import SolverOptions
from jcmps.kernels import hs_lattice_scale, lattice_constants
from jcmps.scenes.geometry import block

RE = 3.1


def _cloud(seed=0, nx=12, ny=10, jitter=0.25):
    """A jittered lattice (l0 = 1): a liquid lower half, a gas upper half, dummy particles along the bottom row and
    wall particles above them (each dummy carrying its nearest wall particle's pressure), free-surface (Dirichlet)
    rows along the top row, density 1000 / 1.2."""
    rng = np.random.default_rng(seed)
    pos = np.asarray(block(0.0, 0.0, nx, ny, 1.0)) + rng.uniform(-jitter, jitter, (2, nx * ny))
    pos = jnp.asarray(pos)
    n = pos.shape[1]
    grid = neighbors.make_grid((-2, -2), (nx + 2, ny + 2), RE, 1.0, RE)
    active = jnp.ones(n, bool)
    nl = neighbors.build(pos, active, grid, RE)
    assert not bool(nl.list_overflow) and not bool(nl.cell_overflow)
    pairs = ops.pair_geometry(pos, nl.idx)
    y = pos[1]
    dummy = y < 0.5
    wall = (y >= 0.5) & (y < 1.5)
    gas = (y > ny / 2) & ~wall
    liquid = ~gas & ~wall & ~dummy
    fluid = ~wall & ~dummy
    dirichlet = y > ny - 1.5
    pn = np.asarray(pos)
    walls = np.nonzero(np.asarray(wall))[0]
    near = walls[np.argmin(((pn[:, :, None] - pn[:, None, walls]) ** 2).sum(0), axis=1)]
    carrier = jnp.asarray(np.where(np.asarray(dummy), near, np.arange(n)).astype(np.int32))
    rho = jnp.where(gas, 1.2, 1000.0)
    kappa = jnp.where(gas, 1.0 / (1.2 * 340.0**2), 1.0 / (1000.0 * 100.0**2))
    kappa = jnp.where(fluid, kappa, 0.0)
    return pos, pairs, dict(active=active, wall=wall, gas=gas, liquid=liquid, fluid=fluid, dirichlet=dirichlet,
                            rho=rho, kappa=kappa, member=~dummy, carrier=carrier)


def _operator(pairs, c, phase_rows=True, scale=None, carriers=True):
    n0 = lattice_constants(RE).n0
    s = hs_lattice_scale(RE) if scale is None else scale
    fwd, rev = proj.pair_masks(pairs, RE, c["active"], c["gas"] if phase_rows else None,
                               c["liquid"] if phase_rows else None)
    return proj.build(pairs, RE, n0, s, s / hs_lattice_scale(RE), fwd, rev, c["rho"], c["fluid"],
                      c["carrier"] if carriers else None)


@pytest.mark.parametrize("phase_rows", [False, True])
def test_gradient_is_minus_the_adjoint_of_the_divergence(phase_rows):
    """M G p = −D^T p: ⟨p, D u⟩ = −⟨M G p, u⟩ for random p, u, and the gather form equals the autodiff transpose."""
    _, pairs, c = _cloud(seed=1)
    op = _operator(pairs, c, phase_rows)
    n = c["rho"].shape[0]
    rng = np.random.default_rng(2)
    u = jnp.asarray(rng.normal(size=(2, n)))
    p = jnp.asarray(rng.normal(size=n))
    lhs = jnp.dot(p, proj.divergence(op, u))
    rhs = -jnp.sum(proj.gradient(op, p) * u)
    assert abs(float(lhs - rhs)) <= 1e-12 * float(jnp.abs(lhs) + jnp.abs(rhs))
    (dt_p,) = jax.linear_transpose(lambda v: proj.divergence(op, v), u)(p)
    np.testing.assert_allclose(np.asarray(-proj.gradient(op, p)), np.asarray(dt_p), rtol=1e-11, atol=1e-12)
    if phase_rows:
        # a liquid row without its gas neighbours is not a symmetric pair form: G must use the reverse mask
        wrong = op._replace(rx=op.cx, ry=op.cy)
        assert float(jnp.max(jnp.abs(proj.gradient(wrong, p) - proj.gradient(op, p)))) > 1e-3


def test_gradient_is_exact_for_linear_pressure_on_the_lattice():
    """On the unperturbed lattice with the lattice HS normalisation, G p = ∇p for a linear p (interior)."""
    nx = ny = 14
    pos = jnp.asarray(block(0.0, 0.0, nx, ny, 1.0))
    grid = neighbors.make_grid((-2, -2), (nx + 2, ny + 2), RE, 1.0, RE)
    active = jnp.ones(pos.shape[1], bool)
    pairs = ops.pair_geometry(pos, neighbors.build(pos, active, grid, RE).idx)
    n0 = lattice_constants(RE).n0
    fwd, rev = proj.pair_masks(pairs, RE, active)
    op = proj.build(pairs, RE, n0, hs_lattice_scale(RE), 1.0, fwd, rev, jnp.ones(pos.shape[1]), active)
    p = 3.0 * pos[0] - 2.0 * pos[1] + 7.0
    g = np.asarray(proj.gradient(op, p))
    inner = np.asarray((pos[0] > 3.5) & (pos[0] < nx - 4.5) & (pos[1] > 3.5) & (pos[1] < ny - 4.5))
    np.testing.assert_allclose(g[0][inner], 3.0, rtol=1e-12)
    np.testing.assert_allclose(g[1][inner], -2.0, rtol=1e-12)


def _dense(system, n):
    eye = jnp.eye(n)
    return np.asarray(jax.vmap(lambda e: proj.matvec(system, e))(eye)).T


@pytest.mark.parametrize("carriers", [False, True])
def test_operator_is_symmetric_positive_definite(carriers):
    _, pairs, c = _cloud(seed=3)
    op = _operator(pairs, c, carriers=carriers)
    n = c["rho"].shape[0]
    dt = 0.5 / 100.0
    system = proj.assemble(op, c["member"], c["dirichlet"], c["kappa"], jnp.zeros(n), jnp.zeros(n), dt)
    rng = np.random.default_rng(4)
    x, y = (jnp.where(system.unknown, jnp.asarray(rng.normal(size=n)), 0.0) for _ in range(2))
    xay = float(jnp.dot(x, proj.matvec(system, y)))
    yax = float(jnp.dot(y, proj.matvec(system, x)))
    assert abs(xay - yax) <= 1e-13 * (abs(xay) + abs(yax))
    a = _dense(system, n)
    np.testing.assert_allclose(a, a.T, atol=1e-13)
    if not carriers:  # the exact diagonal scales Â to a unit diagonal (with carriers: cross terms left out)
        np.testing.assert_allclose(np.diag(a), 1.0, rtol=1e-12)
    assert np.linalg.eigvalsh(0.5 * (a + a.T)).min() > 0
    # incompressible, Dirichlet rows only at the top: still definite
    system0 = proj.assemble(op, c["member"], c["dirichlet"], jnp.zeros(n), jnp.zeros(n), jnp.zeros(n), dt)
    a0 = _dense(system0, n)
    assert np.linalg.eigvalsh(0.5 * (a0 + a0.T)).min() > 0


@pytest.mark.parametrize("carriers,difference", [(False, False), (True, False), (True, True)])
def test_projected_velocity_meets_the_divergence_target(carriers, difference):
    """u^{k+1} = u* − Δt W M G E p with p from the CG solve: κ(p − p^k)/Δt + E^T(D u^{k+1} − X) = 0 (X a random
    ECS-like term; E^T adds a dummy's row to its wall's, the identity without carriers) at every unknown row, to the
    solver tolerance; with ``difference`` the projection uses the difference form G_d and the PPE its operator
    (GMRES). With G replaced by the form of the other mask (not −D^T) the same solve leaves an O(1) divergence
    error."""
    _, pairs, c = _cloud(seed=5)
    op = _operator(pairs, c, carriers=carriers)
    n = c["rho"].shape[0]
    dt = 0.5 / 100.0
    rng = np.random.default_rng(6)
    u_star = jnp.where(c["fluid"], jnp.asarray(rng.normal(size=(2, n))), 0.0)
    extra = jnp.asarray(rng.normal(size=n))
    p_old = jnp.where(c["member"], jnp.asarray(rng.normal(size=n)) * 100.0, 0.0)
    source = -proj.divergence(op, u_star) + extra
    system = proj.assemble(op, c["member"], c["dirichlet"], c["kappa"], source, p_old, dt)
    opts = SolverOptions(tol=1e-12, max_iters=2000, preconditioner="none", density_tol=0.0)
    kdt = system.kappa_dt2
    apply_fn = (lambda pp: proj.apply_difference(op, pp, kdt)) if difference else None
    sol = proj.solve(system, jnp.zeros(n), opts, None, apply_fn)
    assert bool(sol.converged)
    p = sol.p
    u_new = u_star - dt * proj.acceleration(op, p, difference)
    res = c["kappa"] * (p - p_old) / dt + proj.gather_rows(op, proj.divergence(op, u_new) - extra)
    scale = float(jnp.max(jnp.abs(source)))
    unk = np.asarray(system.unknown)
    assert np.max(np.abs(np.asarray(res)[unk])) < 1e-9 * scale
    if difference:
        return
    # a gradient that is not −M⁻¹D^T (the reverse mask dropped) does not project onto the target
    wrong = op._replace(rx=op.cx, ry=op.cy)
    u_bad = u_star - dt * proj.acceleration(wrong, p)
    res_bad = c["kappa"] * (p - p_old) / dt + proj.gather_rows(op, proj.divergence(op, u_bad) - extra)
    assert np.max(np.abs(np.asarray(res_bad)[unk])) > 1e-3 * scale


def test_solve_gradient_matches_finite_difference():
    """The solve is differentiable (implicit adjoint): d(Σ p²)/d(κ scale) against a central difference."""
    _, pairs, c = _cloud(seed=7, nx=8, ny=8)
    op = _operator(pairs, c)
    n = c["rho"].shape[0]
    dt = 0.5 / 100.0
    rng = np.random.default_rng(8)
    source = jnp.asarray(rng.normal(size=n))
    opts = SolverOptions(tol=1e-13, max_iters=2000, preconditioner="none", density_tol=0.0)

    def f(a):
        system = proj.assemble(op, c["member"], c["dirichlet"], a * c["kappa"], source, jnp.zeros(n), dt)
        return jnp.sum(proj.solve(system, jnp.zeros(n), opts).p ** 2)

    g = float(jax.grad(f)(1.0))
    h = 1e-4
    fd = (float(f(1.0 + h)) - float(f(1.0 - h))) / (2 * h)
    assert abs(g - fd) <= 1e-5 * abs(fd)


def test_projection_option_is_checked():
    from jcmps.config import ConfigError
    from jcmps.simulation import load_config

    assert load_config("piston", ["scheme.projection=exact"]).scheme.projection == "exact"
    assert load_config("piston").scheme.projection == "mps"
    with pytest.raises(ConfigError, match="scheme.projection"):
        load_config("piston", ["scheme.projection=adjoint"])


def test_uniform_pressure_exerts_no_force_next_to_a_wall_with_carriers():
    """Three dummy rows under a wall row under fluid (unperturbed lattice): with every dummy carrying the pressure of
    the wall particle above it, a uniform pressure gives G E p = 0 at the fluid next to the wall; with dummies
    carrying none (``projection_dummies = "none"``) it pulls that fluid towards the wall."""
    nx, ny = 16, 12
    pos = jnp.asarray(block(0.0, 0.0, nx, ny, 1.0))
    n = pos.shape[1]
    grid = neighbors.make_grid((-2, -2), (nx + 2, ny + 2), RE, 1.0, RE)
    active = jnp.ones(n, bool)
    pairs = ops.pair_geometry(pos, neighbors.build(pos, active, grid, RE).idx)
    x, y = np.asarray(pos[0]), np.asarray(pos[1])
    dummy, wall = y < 3.0, (y > 3.0) & (y < 4.0)  # rows at y = 0.5, 1.5, 2.5 and 3.5
    walls = np.nonzero(wall)[0]
    above = walls[np.argmin(np.abs(x[:, None] - x[walls][None, :]), axis=1)]  # the wall particle above
    carrier = jnp.asarray(np.where(dummy, above, np.arange(n)).astype(np.int32))
    fluid = jnp.asarray(~dummy & ~wall)
    fwd, rev = proj.pair_masks(pairs, RE, active)
    n0 = lattice_constants(RE).n0
    p = jnp.where(jnp.asarray(dummy), 0.0, 1000.0)
    near = (y > 4.0) & (y < 7.0) & (x > 3.6) & (x < nx - 3.6)
    for carry, expect_zero in ((carrier, True), (None, False)):
        op = proj.build(pairs, RE, n0, hs_lattice_scale(RE), 1.0, fwd, rev, jnp.ones(n), fluid, carry)
        g = np.asarray(proj.gradient(op, proj.extend(op, p)))[:, near]
        if expect_zero:
            assert np.max(np.abs(g)) < 1e-9
        else:
            # G points away from the wall (the row next to it most): the acceleration −G/ρ pulls into it
            assert np.max(g[1]) > 100.0 and np.min(g[1]) > -1e-9


@pytest.mark.parametrize("rows", ["all", "gas"])
def test_balanced_divergence_has_no_force_from_a_uniform_pressure(rows):
    """``"exact_sum"`` / ``"exact_sum_gas"``: D_b = D + diag(b) has zero column sums on the balanced rows, with the
    phase masks (m_jk ≠ m_kj at the interface) and carriers, so a uniform pressure exerts no force there (the
    unbalanced adjoint G pushes with (p/M)(t_k + s_k)); −D_b^T is the gradient's transpose; A_b is symmetric
    positive definite with its exact diagonal; and the projected velocity meets D_b u^{k+1} = target to the solver
    tolerance."""
    _, pairs, c = _cloud(seed=9)
    base = _operator(pairs, c)
    n = c["rho"].shape[0]
    on = jnp.ones(n, bool) if rows == "all" else c["gas"]
    op = proj.balanced(base, on)
    rng = np.random.default_rng(10)
    p = jnp.asarray(rng.normal(size=n))
    (dt_p,) = jax.linear_transpose(lambda v: proj.divergence(op, v), jnp.zeros((2, n)))(p)
    np.testing.assert_allclose(np.asarray(-proj.gradient(op, p)), np.asarray(dt_p), rtol=1e-11, atol=1e-12)
    uniform = jnp.full(n, 1000.0)
    push = np.asarray(jnp.max(jnp.abs(proj.gradient(op, uniform)), axis=0))
    push0 = np.asarray(jnp.max(jnp.abs(proj.gradient(base, uniform)), axis=0))
    balanced_rows = np.asarray(on)
    assert push[balanced_rows].max() < 1e-9 and push0[balanced_rows].max() > 1.0
    np.testing.assert_array_equal(push[~balanced_rows], push0[~balanced_rows])

    dt = 0.5 / 100.0
    u_star = jnp.where(c["fluid"], jnp.asarray(rng.normal(size=(2, n))), 0.0)
    extra = jnp.asarray(rng.normal(size=n))
    source = -proj.divergence(op, u_star) + extra
    system = proj.assemble(op, c["member"], c["dirichlet"], c["kappa"], source, jnp.zeros(n), dt)
    a = _dense(system, n)
    np.testing.assert_allclose(a, a.T, atol=1e-13)
    assert np.linalg.eigvalsh(0.5 * (a + a.T)).min() > 0
    opts = SolverOptions(tol=1e-12, max_iters=2000, preconditioner="none", density_tol=0.0)
    sol = proj.solve(system, jnp.zeros(n), opts)
    assert bool(sol.converged)
    u_new = u_star - dt * proj.acceleration(op, sol.p)
    res = c["kappa"] * sol.p / dt + proj.gather_rows(op, proj.divergence(op, u_new) - extra)
    assert np.max(np.abs(np.asarray(res)[np.asarray(system.unknown)])) < 1e-9 * float(jnp.max(jnp.abs(source)))
