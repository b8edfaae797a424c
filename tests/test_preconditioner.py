"""PPE preconditioners: symmetric positive definite maps that change how fast CG converges, not what it solves.

* the Chebyshev preconditioner and the multigrid V-cycle are symmetric positive definite (dense check);
* the cell-grid multigrid's coarse operators are the Galerkin products Pᵀ A P (against dense matrices);
* a preconditioned solve gives the plain CG solution to the tolerance, in fewer iterations;
* a short dam break has the same pressure history with and without the preconditioner.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcmps import kernels, neighbors, operators as ops, ppe
from jcmps.config import SolverOptions
from jcmps.scenes.geometry import block
from jcmps.simulation import Simulation, load_config

L0 = 0.01
RE = 3.1


# the solve as a step calls it, compiled (op by op, a solve of many CG iterations takes tens of seconds)
jitted_solve = jax.jit(ppe.solve, static_argnums=(3, 5))


def system_on_grid(n=24, jitter=0.15, seed=3, dt=1e-3):
    """A jittered n × n block of water under air with a free surface on top, its neighbour grid and cells."""
    rng = np.random.default_rng(seed)
    pos = block(0.0, 0.0, n, n, L0) + rng.uniform(-jitter, jitter, (2, n * n)) * L0
    rad = RE * L0
    grid = neighbors.make_grid(pos.min(axis=1) - L0, pos.max(axis=1) + L0, rad, L0, rad, margin=2.5)
    pos = jnp.asarray(pos)
    nl = neighbors.build(pos, jnp.ones(pos.shape[1], bool), grid, rad)
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    pairs = ops.pair_geometry(pos, nl.idx)
    c = kernels.lattice_constants(RE)
    member = np.ones(n * n, bool)
    member[rng.choice(n * n, 12, replace=False)] = False
    dirichlet = (np.asarray(pos[1]) > (n - 2.5) * L0) & member
    rho = np.where(np.asarray(pos[1]) > 0.6 * n * L0, 1.2, 1000.0)
    kappa = np.where(member, 1.0 / (rho * 340.0**2), 0.0)
    lap_w = ops.hl_weights(pairs, rad, c.n0, kernels.hl_lattice_scale(RE), jnp.asarray(member))
    system = ppe.assemble(lap_w, pairs.j, jnp.asarray(member), jnp.asarray(dirichlet), jnp.asarray(rho),
                          jnp.asarray(kappa), jnp.asarray(rng.normal(size=n * n) * 10.0),
                          jnp.asarray(rng.uniform(0, 100, n * n)), dt)
    return system, pairs.j, neighbors.cell_coords(pos, grid), grid.shape


@pytest.fixture(scope="module")
def sysgrid():
    return system_on_grid()


@pytest.fixture(scope="module")
def small_sysgrid():
    return system_on_grid(n=14)


def dense_map(fn, n):
    return np.asarray(jax.jit(jax.vmap(fn))(jnp.eye(n))).T


def stencil_dense(stencil):
    """The (cx cy) × (cx cy) matrix of a 9-point stencil, row (x, y), column (x + a, y + b)."""
    st = np.asarray(stencil)
    cx, cy = st.shape[:2]
    out = np.zeros((cx * cy, cx * cy))
    for x in range(cx):
        for y in range(cy):
            for a in (-1, 0, 1):
                for b in (-1, 0, 1):
                    if 0 <= x + a < cx and 0 <= y + b < cy:
                        out[x * cy + y, (x + a) * cy + y + b] += st[x, y, a + 1, b + 1]
    return out


@pytest.mark.parametrize("kind,extra", [("chebyshev", {}), ("multigrid", {}),
                                        ("multigrid", {"smoother_degree": 2, "smoother_ratio": 4.0,
                                                       "multigrid_coarsest": 4})])
def test_preconditioner_is_symmetric_positive_definite(small_sysgrid, kind, extra):
    system, j, cells, shape = small_sysgrid
    opts = SolverOptions(preconditioner=kind, multigrid_float32=False, **extra)
    m = ppe.preconditioner(system, j, opts, cells, shape)
    n = system.rhs.shape[0]
    M = dense_map(m, n)
    np.testing.assert_allclose(M, M.T, atol=1e-12 * np.abs(M).max())
    unknown = np.asarray(system.unknown)
    Mu = M[np.ix_(unknown, unknown)]
    assert np.linalg.eigvalsh(0.5 * (Mu + Mu.T)).min() > 0
    # and it is a useful approximate inverse: M Â has a much smaller condition number than Â
    A = dense_map(lambda y: ppe.matvec(system, j, y), n)[np.ix_(unknown, unknown)]
    ev_a = np.linalg.eigvalsh(A)
    ev_ma = np.sort(np.real(np.linalg.eigvals(Mu @ A)))
    assert ev_ma[-1] / ev_ma[0] < 0.2 * ev_a[-1] / ev_a[0]


def test_multigrid_coarse_operators_are_galerkin_products(sysgrid):
    system, j, cells, shape = sysgrid
    mg = ppe.multigrid(system, j, cells, shape, coarsest=4)
    assert len(mg.levels) >= 3
    n = system.rhs.shape[0]
    unknown = np.asarray(system.unknown)
    A = dense_map(lambda y: ppe.matvec(system, j, y), n)
    nx, ny = shape
    cell = np.asarray(mg.cell)
    P = np.zeros((n, nx * ny))
    P[unknown, cell[unknown]] = 1.0
    Ac = P.T @ A @ P
    for k, lv in enumerate(mg.levels):
        cx, cy = lv.stencil.shape[:2]
        S = stencil_dense(lv.stencil)
        if k == 0:  # the stencil matvec is the dense product
            u = np.random.default_rng(0).normal(size=(cx, cy))
            np.testing.assert_allclose(np.asarray(ppe.stencil_matvec(lv.stencil, jnp.asarray(u))).ravel(),
                                       S @ u.ravel(), rtol=1e-12, atol=1e-12)
        full = np.diag(Ac) != 0
        assert full.sum() >= 1
        tol = 1e-12 * np.abs(Ac).max()
        np.testing.assert_allclose(S[np.ix_(full, full)], Ac[np.ix_(full, full)], atol=tol)
        # aggregates without unknowns: decoupled rows with a positive diagonal
        assert np.all(S[~full][:, full] == 0) and np.all(S[full][:, ~full] == 0)
        assert np.all(np.diag(S)[~full] > 0)
        # next level: 2 × 2 aggregates of this grid
        R = np.zeros((cx * cy, ((cx + 1) // 2) * ((cy + 1) // 2)))
        xs, ys = np.meshgrid(np.arange(cx), np.arange(cy), indexing="ij")
        R[(xs * cy + ys).ravel(), ((xs // 2) * ((cy + 1) // 2) + ys // 2).ravel()] = 1.0
        Ac = R.T @ Ac @ R
    # the coarsest level is solved exactly by its Cholesky factor
    L = np.asarray(mg.coarse_factor)
    S = stencil_dense(mg.levels[-1].stencil)
    np.testing.assert_allclose(L @ L.T, S, atol=1e-12 * np.abs(S).max())


@pytest.mark.parametrize("kind,f32", [("chebyshev", False), ("multigrid", False), ("multigrid", True)])
def test_preconditioned_solve_matches_plain_cg(sysgrid, kind, f32):
    system, j, cells, shape = sysgrid
    guess = jnp.zeros_like(system.rhs)
    plain = jitted_solve(system, j, guess, SolverOptions(tol=1e-11, preconditioner="none", density_tol=0.0), cells, shape)
    pre = jitted_solve(system, j, guess, SolverOptions(tol=1e-11, preconditioner=kind, multigrid_float32=f32, density_tol=0.0),
                    cells, shape)
    assert bool(plain.converged) and bool(pre.converged) and float(pre.residual) <= 1e-11
    p0 = np.asarray(plain.p)
    assert np.max(np.abs(np.asarray(pre.p) - p0)) <= 1e-8 * np.max(np.abs(p0))
    assert int(pre.iters) < 0.5 * int(plain.iters)


def test_jacobi_is_plain_cg_on_the_unit_diagonal_operator(sysgrid):
    system, j, cells, shape = sysgrid
    assert ppe.preconditioner(system, j, SolverOptions(preconditioner="jacobi"), cells, shape) is None


@pytest.mark.slow
def test_dam_break_pressure_history_is_unchanged_by_the_preconditioner():
    over = ["run.progress=false", "run.t_end=0.03", "solver.density_tol=0"]  # the relative tolerance alone
    plain = Simulation(load_config("dam_break_ko", over + ["solver.preconditioner=none"])).run()
    mg = Simulation(load_config("dam_break_ko", over + ["solver.preconditioner=multigrid"])).run()
    rp, rm = plain.records, mg.records
    assert np.all(rp.converged) and np.all(rm.converged)
    assert np.mean(rm.cg_iters) < 0.5 * np.mean(rp.cg_iters)
    # p ~ ρ g H (a few kPa); tolerance 1e-8 per solve, compounded over the steps through the positions
    scale = np.max(np.abs(rp.probes)) + np.max(np.asarray(plain.state.p))
    np.testing.assert_allclose(rm.probes, rp.probes, atol=1e-6 * scale)
    np.testing.assert_allclose(np.asarray(mg.state.p), np.asarray(plain.state.p), atol=1e-6 * scale)
    np.testing.assert_allclose(np.asarray(mg.state.pos), np.asarray(plain.state.pos), atol=1e-9)
