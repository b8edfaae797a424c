"""The slip-frame HS source of body wall rows (``scheme.wall_source = "slip"``, ``operators.dndt_hs_slip``)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jcmps  # noqa: F401  (enables float64)
from jcmps import neighbors
from jcmps import operators as ops
from jcmps.config import ConfigError
from jcmps.simulation import Simulation, load_config

L0 = 0.01
RE = 3.1 * L0


def wall_with_fluid(fluid_behind_only: bool):
    """A straight wall along y = 0 (wall row at y = 0, three dummy rows below, |x| <= 8 l0), fluid above it at
    y = 1..6 l0: everywhere (a full kernel) or only at x <= 0 (the wall particle at the origin sits at a wetting
    front). Returns positions (2, N), the fluid mask, the index of the wall particle at the origin."""
    pts, fl = [], []
    for iy in range(-3, 7):
        for ix in range(-8, 9):
            if iy > 0 and fluid_behind_only and ix > 0:
                continue
            pts.append((ix * L0, iy * L0))
            fl.append(iy > 0)
    pos = np.array(pts).T
    centre = int(np.argmin(np.hypot(pos[0], pos[1])))
    return jnp.asarray(pos), jnp.asarray(fl), centre


def pairs_of(pos):
    lo, hi = np.asarray(pos).min(axis=1) - L0, np.asarray(pos).max(axis=1) + L0
    grid = neighbors.make_grid(lo, hi, RE, L0, RE, margin=2.5)
    nl = neighbors.build(pos, jnp.ones(pos.shape[1], bool), grid, RE)
    assert not bool(nl.cell_overflow) and not bool(nl.list_overflow)
    return ops.pair_geometry(pos, nl.idx)


def tangent_at(n, i):
    t = np.zeros((2, n))
    t[0, i] = 1.0
    return jnp.asarray(t)


def sources(pos, fluid, centre, vel):
    pairs = pairs_of(pos)
    t = tangent_at(pos.shape[1], centre)
    full = np.asarray(ops.dndt_hs(pairs, vel, RE))
    slip = np.asarray(ops.dndt_hs_slip(pairs, vel, RE, t, fluid))
    return full, slip


def test_uniform_slip_past_a_wetting_front_is_no_compression():
    # fluid sliding uniformly along the wall over a kernel that is dry ahead: the full HS source of the wall row
    # reads compression, although the fluid moves rigidly; in the sliding frame it is zero
    pos, fluid, c = wall_with_fluid(fluid_behind_only=True)
    vel = jnp.where(fluid, jnp.array([[2.0], [0.0]]), 0.0)
    full, slip = sources(pos, fluid, c, vel)
    assert full[c] > 0.1 * 2.0 * RE / L0**2  # a sizeable spurious compression rate
    assert abs(slip[c]) < 1e-9 * abs(full[c])


def test_normal_approach_is_kept():
    # fluid approaching the wall (uniform normal velocity): no slip to remove, the compression is the full source's
    pos, fluid, c = wall_with_fluid(fluid_behind_only=True)
    vel = jnp.where(fluid, jnp.array([[0.0], [-1.0]]), 0.0)
    full, slip = sources(pos, fluid, c, vel)
    assert full[c] > 0
    assert slip[c] == pytest.approx(full[c], rel=1e-12)
    # with a uniform slip added, the sliding-frame source is still the approach's alone
    vel2 = jnp.where(fluid, jnp.array([[3.0], [-1.0]]), 0.0)
    _, slip2 = sources(pos, fluid, c, vel2)
    assert slip2[c] == pytest.approx(full[c], rel=1e-9)


def test_stretching_along_the_wall_is_kept():
    # u_t = a x over a full kernel: the wall row sees the expansion ∂u_t/∂s = a (a negative Dn/Dt); the mean slip
    # is zero by symmetry, so the sliding-frame source equals the full one
    pos, fluid, c = wall_with_fluid(fluid_behind_only=False)
    a = 50.0
    vel = jnp.where(fluid, jnp.stack([a * pos[0], jnp.zeros_like(pos[0])]), 0.0)
    full, slip = sources(pos, fluid, c, vel)
    assert full[c] < 0
    assert slip[c] == pytest.approx(full[c], rel=1e-9)
    # on a full, symmetric kernel a uniform slip changes neither
    vel_u = vel + jnp.where(fluid, jnp.array([[1.5], [0.0]]), 0.0)
    full_u, slip_u = sources(pos, fluid, c, vel_u)
    assert full_u[c] == pytest.approx(full[c], rel=1e-9)
    assert slip_u[c] == pytest.approx(full[c], rel=1e-9)


def test_rows_without_tangent_keep_the_full_source():
    pos, fluid, c = wall_with_fluid(fluid_behind_only=True)
    rng = np.random.default_rng(1)
    vel = jnp.asarray(rng.normal(size=pos.shape))
    full, slip = sources(pos, fluid, c, vel)
    others = np.arange(pos.shape[1]) != c
    np.testing.assert_array_equal(slip[others], full[others])


def test_no_effect_without_bodies():
    # the hydrostatic tank has no body: its walls have no normal, so the option changes nothing
    def run(extra):
        sim = Simulation(load_config("hydrostatic", ["l0=0.02", "run.progress=false"] + extra))
        state, _ = sim._chunk(sim.state, 5)
        return np.asarray(state.pos), np.asarray(state.p)

    (x0, p0), (x1, p1) = run([]), run(["scheme.wall_source=slip"])
    np.testing.assert_array_equal(x0, x1)
    np.testing.assert_array_equal(p0, p1)


def test_bad_wall_source_is_a_config_error():
    with pytest.raises(ConfigError, match="wall_source"):
        load_config("wedge_entry", ["scheme.wall_source=sideways"])
    with pytest.raises(ConfigError, match="wall_source"):
        load_config("wedge_entry", ["scheme.wall_source=slip", "scheme.projection=exact"])
