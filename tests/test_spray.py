"""Two spray drops meeting head-on in free flight (no gravity, no walls): a collision of liquid fragments.

Each drop is a column of three particles, l0 apart; the drops approach along x at a relative speed U, their
facing particles 0.5 l0 apart (0.42 l0 in the predicted geometry, inside the collision distance). Every particle
then has n ≈ n0 or more (the facing neighbour alone gives w = re/r − 1 ≈ 4 ≈ 0.6 n0) but only 5 neighbours,
against N0 = 12 on the lattice and 8 on a flat free surface (the rule takes fewer than 0.65 N0 = 7.8). Momentum is conserved by every model; kinetic energy
must not grow in an inelastic collision: after the step the drops separate at e·U (the collision model's
restitution e), never faster than they met.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jcmps import neighbors
from jcmps.config import Scheme, SolverOptions
from jcmps.particles import FLUID, Physics, make_state
from jcmps.integrate import advance
from jcmps.model import Model

L0 = 0.01
U = 2.0  # relative approach speed [m/s]
DT = 4e-4  # the drops close 0.08 l0 in the step


def _collide(surface_count: float):
    d = 0.5 * L0
    pos = np.array([[-d / 2] * 3 + [d / 2] * 3, [0.0, L0, 2 * L0] * 2]) + 0.5
    vel = np.array([[U / 2] * 3 + [-U / 2] * 3, [0.0] * 6])
    kind = np.full(6, FLUID)
    scheme = dataclasses.replace(Scheme(), surface_count=surface_count)
    re = max(scheme.re_n, scheme.re_ppe) * L0
    grid = neighbors.make_grid((0.0, 0.0), (1.0, 1.0), re, L0, re)
    model = Model(scheme, SolverOptions(), grid, L0)
    phys = Physics(rho=jnp.array([1000.0]), nu=jnp.array([1e-6]), cs=jnp.array([1500.0]),
                   gravity=jnp.zeros(2), dt=jnp.asarray(DT), ecs_bounds=jnp.zeros(2))
    new, rec = advance(make_state(pos, kind, vel=vel), phys, model)
    return np.asarray(new.vel), np.asarray(new.p), vel


def _separation_speed(v):
    return float(np.mean(v[0, 3:]) - np.mean(v[0, :3]))


def test_colliding_spray_drops_do_not_gain_energy():
    v, p, v0 = _collide(Scheme().surface_count)
    m = 1000.0 * L0**2
    np.testing.assert_allclose(np.sum(v, axis=1), np.sum(v0, axis=1), atol=1e-9)  # momentum
    assert 0.5 * m * np.sum(v**2) <= 0.5 * m * np.sum(v0**2) * (1 + 1e-9)
    assert np.all(p == 0.0)  # every fragment particle is a free-surface row
    restitution = Scheme().restitution
    assert _separation_speed(v) == pytest.approx(restitution * U, rel=0.05)


def test_without_the_count_rule_the_drops_read_as_interior_and_blow_apart():
    """The failure the rule removes (the 1 cm Lobovsky dam break past t ≈ 1 s): the fragments take a pressure that
    sends them apart faster than they met, with several times the kinetic energy they had."""
    v, p, v0 = _collide(0.0)
    assert p.max() > 0
    assert _separation_speed(v) > U
    assert np.sum(v**2) > 2 * np.sum(v0**2)


def test_count_threshold_lies_between_a_corner_and_a_flat_free_surface():
    """On a lattice block (20 × 10 particles) the count within re_n = 2.1 l0 is 8 in the flat top row (the n-test's
    business, left alone), 11 in the row below, 12 inside and 5 at a convex corner: the default rule
    (count < 0.65 N0 = 7.8) takes the corner and leaves every row of a flat surface to the n-test."""
    from jcmps import operators as ops
    from jcmps.kernels import lattice_constants

    nx, ny = 20, 10
    gx, gy = np.meshgrid(np.arange(nx) * L0, np.arange(ny) * L0, indexing="ij")
    pos = jnp.asarray(np.stack([gx.ravel(), gy.ravel()]) + 0.1)
    grid = neighbors.make_grid((0.0, 0.0), (1.0, 1.0), 3.1 * L0, L0, 3.1 * L0)
    nl = neighbors.build(pos, jnp.ones(nx * ny, bool), grid, 3.1 * L0)
    count = np.asarray(ops.neighbor_count(ops.pair_geometry(pos, nl.idx), 2.1 * L0)).reshape(nx, ny)
    n0_count = lattice_constants(2.1).count
    threshold = Scheme().surface_count * n0_count
    assert n0_count == 12 and count[10, 5] == 12
    assert count[10, ny - 1] == 8 and count[10, ny - 2] == 11 and count[nx - 1, ny - 1] == 5
    assert count[10, ny - 1] >= threshold > count[nx - 1, ny - 1]


def test_count_rule_leaves_rows_that_border_gas():
    """A convex liquid corner has 5 neighbours within 2.1 l0 (fewer than 0.65 N0 = 7.8): in void it is a free-surface
    row by the count rule; bordered by an expanded gas (spacing 2 l0, so the count stays low) it is not, since its
    PPE row couples to the gas rows. Without the bordering rows (single phase) the rule counts every neighbour."""
    from jcmps import operators as ops
    from jcmps.scheme.surface import borders_gas, fragment_rows

    liquid = np.array([[x, y] for x in range(4) for y in range(4)], float).T  # corner at (3, 3)
    steps = np.arange(-1.5, 8.0, 2.0)
    gas = np.array([[x, y] for x in steps for y in steps if x > 4 or y > 4], float).T  # 2 l0 apart, beyond the liquid
    pos = jnp.asarray(np.concatenate([liquid, gas], axis=1))
    is_gas = jnp.asarray(np.r_[np.zeros(liquid.shape[1], bool), np.ones(gas.shape[1], bool)])
    grid = neighbors.make_grid((-3.0, -3.0), (11.0, 11.0), 2.1, 1.0, 2.1)
    everyone = jnp.ones(pos.shape[1], bool)
    pairs = ops.pair_geometry(pos, neighbors.build(pos, everyone, grid, 2.1).idx)
    corner = 15  # (3, 3)
    assert np.allclose(np.asarray(pos[:, corner]), [3.0, 3.0])
    count_liquid = np.asarray(ops.neighbor_count(pairs, 2.1, ~is_gas))
    assert count_liquid[corner] == 5
    in_void = np.asarray(fragment_rows(pairs, 2.1, ~is_gas, None, 0.65 * 12))
    in_gas = np.asarray(fragment_rows(pairs, 2.1, everyone, borders_gas(pairs, 2.1, is_gas), 0.65 * 12))
    assert in_void[corner] and not in_gas[corner]
    assert np.asarray(ops.neighbor_count(pairs, 2.1, everyone))[corner] < 0.65 * 12  # the gas alone fills no count
