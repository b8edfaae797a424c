"""The fixed-face wall sensor (jcmps.probes) and the free surface's Dirichlet value (jcmps.scheme.surface)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jcmps  # noqa: F401  (enables float64)
from jcmps import operators as ops
from jcmps.particles import FLUID, WALL
from jcmps.probes import Probe, hat_integral, probe_pressures
from jcmps.scenes import geometry
from jcmps.scheme.surface import extrapolation_sums, surface_pressure


def far_wall(l0: float, width: float = 0.4, height: float = 0.3):
    """Tank walls plus a fluid block filling it: positions (2, N), kinds (N,)."""
    pos, kind = geometry.assemble([geometry.tank(width, height, l0), geometry.fluid_block(0.0, 0.0, width, height, l0)])
    return pos, kind


def read(probe: Probe, pos, kind, p, l0):
    member = (kind == FLUID) | (kind == WALL)
    return float(probe_pressures((probe,), jnp.asarray(pos), jnp.asarray(p), jnp.asarray(member), l0=l0)[0])


def test_hat_integral_is_the_cumulative_hat():
    u = np.linspace(-1.5, 1.5, 301)
    numeric = np.cumsum(np.maximum(0.0, 1 - np.abs(u))) * (u[1] - u[0])
    assert np.allclose(np.asarray(hat_integral(jnp.asarray(u))), numeric, atol=0.011)
    assert float(hat_integral(-2.0)) == 0.0 and float(hat_integral(2.0)) == 1.0 and float(hat_integral(0.0)) == 0.5


@pytest.mark.parametrize("l0", [0.02, 0.01, 0.005, 0.0025])
def test_a_linear_wall_pressure_reads_its_value_at_the_face_centre_at_every_l0(l0):
    """p = a + b y + c x: the face average over a symmetric face of a linear field is its value at the centre of
    the face, on the wall surface (x = W), whatever l0 and however the face sits on the lattice."""
    pos, kind = far_wall(l0)
    p = 2000.0 + 3.0e4 * pos[1] + 5.0e3 * pos[0]
    for y in (0.05, 0.0537, 0.1):
        probe = Probe("s", 0.4, y, 0.0025, face=0.005, normal=(1.0, 0.0))
        assert read(probe, pos, kind, p, l0) == pytest.approx(2000.0 + 3.0e4 * y + 5.0e3 * 0.4, rel=1e-12)


def test_a_floor_sensor_reads_the_floor_surface_not_the_wall_layer():
    """On the floor (normal (0, −1)), p = ρ g (H − y) reads ρ g H: the surface y = 0, not the wall layer at −l0/2."""
    l0 = 0.01
    pos, kind = far_wall(l0)
    p = 1000 * 9.81 * (0.3 - pos[1])
    probe = Probe("bottom", 0.2, 0.0, 0.01, face=0.02, normal=(0.0, -1.0))
    assert read(probe, pos, kind, p, l0) == pytest.approx(1000 * 9.81 * 0.3, rel=1e-12)


def test_the_face_average_converges_to_the_continuum_face_mean():
    """p = y² along the wall: the face mean (1/D) ∫ y² dy is approached as l0 → 0 (error O(l0²))."""
    y0, face = 0.05, 0.02
    exact = ((y0 + face / 2) ** 3 - (y0 - face / 2) ** 3) / (3 * face)
    errors = []
    for l0 in (0.01, 0.005, 0.0025):
        pos, kind = far_wall(l0)
        p = pos[1] ** 2
        errors.append(abs(read(Probe("s", 0.4, y0, face / 2, face=face, normal=(1.0, 0.0)), pos, kind, p, l0) - exact))
    assert errors[2] < errors[1] < errors[0]
    assert errors[0] / errors[2] > 8  # second order: 16 ideally


def test_a_dry_wall_reads_zero_and_a_half_wet_face_the_mean_load():
    l0 = 0.005
    pos, kind = far_wall(l0)
    wet = (kind == WALL) | (pos[1] < 0.05)
    p = np.where(wet & (pos[1] < 0.05), 1000.0, 0.0)
    keep = (kind != FLUID) | wet
    pos, kind, p = pos[:, keep], kind[keep], p[keep]
    assert read(Probe("dry", 0.4, 0.2, 0.005, face=0.01, normal=(1.0, 0.0)), pos, kind, p, l0) == 0.0
    half = read(Probe("half", 0.4, 0.05, 0.005, face=0.01, normal=(1.0, 0.0)), pos, kind, p, l0)
    assert 0.35 * 1000 < half < 0.65 * 1000


def test_a_wall_sensor_needs_a_face_and_a_unit_normal():
    with pytest.raises(ValueError, match="unit normal"):
        Probe("s", 0.0, 0.0, 0.01, face=0.01, normal=(1.0, 1.0))
    with pytest.raises(ValueError, match="face"):
        Probe("s", 0.0, 0.0, 0.01, face=-0.01)


def test_the_surface_row_takes_the_pressure_half_a_spacing_inside_the_surface():
    """A water layer at rest with p^k = ρ g (H − l0/2 − y) (the p = 0 rows on the top row): the top row's Dirichlet
    value is −(l0/2) n̂·∇p = ρ g l0/2, and only the rows asked for get one."""
    l0, depth = 0.01, 0.1
    pos = geometry.fluid_block(0.0, 0.0, 0.3, depth, l0)[0]
    from jcmps import kernels, neighbors

    p = 1000 * 9.81 * (depth - l0 / 2 - pos[1])
    re = 2.1 * l0
    n0 = kernels.lattice_constants(2.1).n0
    grid = neighbors.make_grid(tuple(pos.min(axis=1) - l0), tuple(pos.max(axis=1) + l0), 3.1 * l0, l0, 3.1 * l0)
    nl = neighbors.build(jnp.asarray(pos), jnp.ones(pos.shape[1], bool), grid, 3.1 * l0)
    pairs = ops.pair_geometry(jnp.asarray(pos), nl.idx)
    corr = ops.gc_matrix(pairs, re, n0, None, 0.3)[0]
    top = np.isclose(pos[1], depth - l0 / 2) & (pos[0] > 0.05) & (pos[0] < 0.25)  # away from the block's sides
    sums = extrapolation_sums(jnp.asarray(p), pairs, re, n0)
    p_d = np.asarray(surface_pressure(sums["surface_normal"], sums["surface_grad"], l0, jnp.asarray(top), corr))
    assert np.allclose(p_d[top], 1000 * 9.81 * l0 / 2, rtol=1e-9)
    assert np.all(p_d[~top] == 0.0)


def test_a_blended_surface_row_goes_from_an_unknown_to_a_dirichlet_row_continuously():
    """``scheme.surface_blend``'s penalty f = φ/(1 − φ) on a row of a water layer's PPE: f = 0 is the plain system;
    φ → 1 is the Dirichlet row at its surface value p_D (to 1e-3 of the layer's pressure at φ = 0.999); in between
    the row's pressure moves monotonically between the two, and the scaled operator stays symmetric."""
    from jcmps import kernels, neighbors, ppe
    from jcmps.config import SolverOptions

    l0, depth = 0.01, 0.1
    pos = jnp.asarray(geometry.fluid_block(0.0, 0.0, 0.2, depth, l0)[0])
    n = pos.shape[1]
    grid = neighbors.make_grid(tuple(np.asarray(pos).min(axis=1) - l0), tuple(np.asarray(pos).max(axis=1) + l0),
                               3.1 * l0, l0, 3.1 * l0)
    nl = neighbors.build(pos, jnp.ones(n, bool), grid, 3.1 * l0)
    pairs = ops.pair_geometry(pos, nl.idx)
    lap_w = ops.hl_weights(pairs, 3.1 * l0, kernels.lattice_constants(3.1).n0, kernels.hl_lattice_scale(3.1))
    y = np.asarray(pos[1])
    top = jnp.asarray(np.isclose(y, depth - l0 / 2))
    row = int(np.argmin(np.hypot(np.asarray(pos[0]) - 0.1, y - (depth - 2.5 * l0))))  # the third row, mid-layer
    rho, member = jnp.full(n, 1000.0), jnp.ones(n, bool)
    source = jnp.full(n, 5.0)  # a uniform compression: p > 0 under the surface
    opts = SolverOptions(tol=1e-12, density_tol=0.0, preconditioner="none")
    p_d = jnp.where(jnp.arange(n) == row, 50.0, 0.0)

    def solve(dirichlet, penalty):
        system = ppe.assemble(lap_w, pairs.j, member, dirichlet, rho, jnp.zeros(n), source, jnp.zeros(n), 1e-3,
                              False, p_d, penalty)
        coef = np.asarray(system.coef)
        j = np.asarray(pairs.j)
        dense = np.zeros((n, n))
        np.add.at(dense, (np.repeat(np.arange(n), j.shape[1]), j.ravel()), coef.ravel())
        np.testing.assert_allclose(dense, dense.T, atol=1e-14)
        return np.asarray(ppe.solve(system, pairs.j, jnp.zeros(n), opts).p)

    plain = solve(top, None)
    np.testing.assert_allclose(solve(top, jnp.zeros(n)), plain, rtol=1e-10, atol=1e-9)
    dirichlet = solve(top | (jnp.arange(n) == row), None)
    scale = np.max(np.abs(plain))
    at_row = []
    for phi in (0.25, 0.5, 0.9, 0.999):
        f = jnp.where(jnp.arange(n) == row, phi / (1 - phi), 0.0)
        at_row.append(solve(top, f)[row])
    assert plain[row] > at_row[0] > at_row[1] > at_row[2] > at_row[3]
    assert abs(at_row[3] - 50.0) < 1e-3 * scale
    others = np.arange(n) != row  # (a Dirichlet row's own entry is not solved for)
    np.testing.assert_allclose(solve(top, jnp.where(jnp.arange(n) == row, 999.0, 0.0))[others], dirichlet[others],
                               atol=1e-3 * scale)
