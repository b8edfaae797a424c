"""Rigid bodies: geometry of the particle layers, the pressure force, prescribed and free motion, input errors."""

from __future__ import annotations

import math

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

from jcmps import bodies
from jcmps.config import ConfigError
from jcmps.particles import DUMMY, WALL, make_state
from jcmps.simulation import Simulation, load_config
from jcmps.bodies import body_forces
from jcmps.validate import cushion_bound

WEDGE = bodies.wedge_vertices(0.0, 0.0, 0.15, 20.0, 0.04)
L_SHAPE = [(0.0, 0.0), (0.2, 0.0), (0.2, 0.05), (0.06, 0.05), (0.06, 0.12), (0.0, 0.12)]  # one reflex vertex
TWIN_KEEL = [(0.0, 0.02), (0.03, 0.0), (0.06, 0.02), (0.09, 0.0), (0.12, 0.02), (0.12, 0.06), (0.0, 0.06)]


def _perimeter(v):
    v = np.asarray(v, float)
    return float(np.sum(np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1)))


def _area(v):
    v = np.asarray(v, float)
    return 0.5 * abs(float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])))


@pytest.mark.parametrize("vertices", [WEDGE, bodies.rectangle_vertices(0.0, 0.0, 0.2, 0.04), L_SHAPE,
                                      TWIN_KEEL[::-1]])
def test_body_layers_lie_on_the_polygon_and_its_inward_offsets(vertices):
    l0 = 0.005
    pos, kind, normal = bodies.body_particles(vertices, l0)
    wall = kind == WALL
    # the wall layer's n ΔS close the polygon (Σ n ΔS = 0) and add up to its perimeter
    np.testing.assert_allclose(normal[:, wall].sum(axis=1), 0.0, atol=1e-12)
    # divergence theorem, exact for linear integrands: ∮ x n_x dS = ∮ y n_y dS = area, ∮ x n_y dS = 0
    x, y = pos[:, wall]
    nx, ny = normal[:, wall]
    assert np.sum(x * nx) == pytest.approx(_area(vertices), rel=1e-12)
    assert np.sum(y * ny) == pytest.approx(_area(vertices), rel=1e-12)
    assert abs(np.sum(x * ny)) < 1e-12
    assert np.sum(np.linalg.norm(normal[:, wall], axis=0)) <= _perimeter(vertices) + 1e-12
    assert np.all(normal[:, ~wall] == 0)
    # spacing ≈ l0 along the wall; dummies inside, at whole multiples of l0 from the surface
    gaps = np.linalg.norm(np.diff(pos[:, wall], axis=1), axis=0)
    assert np.all(gaps < 1.5 * l0)
    assert np.all(bodies.inside_polygon(pos[:, kind == DUMMY], vertices, 0.0))
    assert not np.any(bodies.inside_polygon(pos[:, wall], vertices, -1e-9))  # on the boundary, not inside
    assert np.sum(kind == DUMMY) > 2 * np.sum(wall)


def test_force_of_a_linear_pressure_is_archimedes_exactly():
    """For p linear in y the midpoint sum −Σ p n ΔS is exact: a uniform p gives no force, a hydrostatic
    p = ρ g (D − y) gives F = ρ g × area upwards."""
    pos, kind, normal = bodies.body_particles(WEDGE, 0.005)
    state = make_state(pos, kind, body=np.zeros(len(kind), np.int32), normal=normal, body_vel=np.zeros((1, 2)))
    rho, g, depth = 1000.0, 9.81, 0.5
    uniform = body_forces(jnp.full(len(kind), 1234.0), state, 1)
    np.testing.assert_allclose(np.asarray(uniform), 0.0, atol=1e-9)
    hydro = body_forces(rho * g * (depth - state.pos[1]), state, 1)
    np.testing.assert_allclose(np.asarray(hydro)[0], [0.0, rho * g * _area(WEDGE)], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("vertices", [L_SHAPE, TWIN_KEEL])
def test_non_convex_force_of_a_linear_pressure_is_exact(vertices):
    """Non-convex bodies: −Σ p n ΔS is exact for any linear p (uniform: no force; p = a + b x + c y: the
    divergence theorem gives F = −(b, c) × area), and the dummies keep l0 clear of the surface and of each other."""
    l0 = 0.005
    pos, kind, normal = bodies.body_particles(vertices, l0)
    state = make_state(pos, kind, body=np.zeros(len(kind), np.int32), normal=normal, body_vel=np.zeros((1, 2)))
    x, y = state.pos
    np.testing.assert_allclose(np.asarray(body_forces(jnp.full(len(kind), 1234.0), state, 1)), 0.0, atol=1e-9)
    force = body_forces(5000.0 + 3000.0 * x - 9810.0 * y, state, 1)
    np.testing.assert_allclose(np.asarray(force)[0], [-3000.0 * _area(vertices), 9810.0 * _area(vertices)],
                               rtol=1e-12, atol=1e-9)
    dist = bodies.boundary_distance(pos, bodies.polygon_ccw(vertices))
    assert np.all(dist[kind == DUMMY] >= 0.5 * l0)
    gaps = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=0) + np.eye(len(kind))
    assert gaps.min() > 0.85 * l0  # no dummy piles onto another where the offset turns a reflex corner


def test_non_convex_inside_test_keeps_the_notch_outside():
    """The fluid in the L's notch (x > 0.06, y > 0.05) is outside the body; points near the reflex corner are
    inside the grown polygon only within the margin, measured to the nearest edge."""
    pts = np.array([[0.1, 0.1], [0.0605, 0.08], [0.1, 0.0505], [0.0605, 0.0505], [0.03, 0.1], [0.07, 0.06]]).T
    np.testing.assert_array_equal(bodies.inside_polygon(pts, L_SHAPE, 0.0), [False, False, False, False, True, False])
    np.testing.assert_array_equal(bodies.inside_polygon(pts, L_SHAPE, 0.001), [False, True, True, True, True, False])
    dist = bodies.boundary_distance(pts, bodies.polygon_ccw(L_SHAPE))
    np.testing.assert_allclose(dist[[0, 3, 4]], [-0.04, -0.0005, 0.02])


def test_a_non_convex_body_keeps_the_water_in_its_notch():
    """place_bodies with a submerged L: the water in the notch (above the lower arm, right of the upright) stays,
    the water inside the body and within 0.75 l0 of it is removed."""
    from jcmps.particles import FLUID
    from jcmps.scenes import geometry
    from jcmps.scenes.slamming import FLUID_CLEARANCE, place_bodies

    l0 = 0.01
    walls = geometry.tank(0.5, 0.4, l0)
    water = geometry.fluid_block(0.0, 0.0, 0.5, 0.3, l0)
    pos, kind = geometry.assemble([walls, water])
    shape = [(x + 0.1, y + 0.1) for x, y in L_SHAPE]
    out = place_bodies(pos, kind, np.zeros(len(kind), np.int32), np.zeros_like(pos), l0,
                       [(shape, bodies.BodyMotion("l", 1.0))])
    fpos = out[0][:, out[1] == FLUID]
    dist = bodies.boundary_distance(fpos, bodies.polygon_ccw(shape))
    assert np.all(dist <= -FLUID_CLEARANCE * l0)  # no water inside or too close
    notch = (fpos[0] > 0.16 + l0) & (fpos[0] < 0.3) & (fpos[1] > 0.15 + l0) & (fpos[1] < 0.22)
    before = (water[0][0] > 0.16 + l0) & (water[0][0] < 0.3) & (water[0][1] > 0.15 + l0) & (water[0][1] < 0.22)
    assert notch.sum() == before.sum() > 0  # the notch is water, as far as the clearance allows


def test_a_face_tap_reports_the_force_on_its_length():
    """A tap reads Σ p |n ΔS| / Σ |n ΔS| over its body's wall particles within its radius: for a pressure linear
    along a straight face that is the pressure at the tap centre (a symmetric tap); fluid particles do not count."""
    from jcmps.probes import Probe, probe_pressures

    l0 = 0.005
    pos, kind, normal = bodies.body_particles(bodies.rectangle_vertices(0.0, 0.0, 0.2, 0.04), l0)
    fluid = np.array([[0.1, 0.1], [-0.001, -0.002]])  # two fluid particles just below the face at x = 0.1
    pos = np.concatenate([pos, fluid], axis=1)
    kind = np.concatenate([kind, [0, 0]])
    body = np.r_[np.zeros(len(kind) - 2, int), -1, -1]
    length = np.r_[np.where(kind[:-2] == WALL, np.hypot(*normal), 0.0), 0.0, 0.0]
    p = 1000.0 + 5.0e4 * pos[0] + np.where(body < 0, 1e6, 0.0)
    tap = Probe("t", 0.1, 0.0, 0.0125, 0, tap=True)
    out = probe_pressures((tap,), jnp.asarray(pos), jnp.asarray(p), jnp.asarray(kind == WALL), jnp.zeros((1, 2)),
                          jnp.asarray(body), jnp.asarray(length))
    assert float(out[0]) == pytest.approx(1000.0 + 5.0e4 * 0.1, rel=1e-12)


@pytest.mark.parametrize("vertices, why", [
    ([(0, 0), (1, 1), (1, 0), (0, 1)], "edges 0 and 2 cross"),  # a bow tie
    ([(0, 0), (2, 0), (2, 1), (1, -0.5), (0, 1)], "cross"),  # an edge through the bottom
    ([(0, 0), (2, 0), (2, 1), (1, 0), (0, 1)], "cross"),  # a vertex touching another edge
    ([(0, 0), (1, 0), (1, 1), (1, 0.5), (1, 2), (0, 2)], "fold back"),
    ([(0, 0), (1, 0), (1, 0), (0, 1)], "repeated vertex"),
    ([(0, 0), (1, 1), (2, 2)], "fold back"),
])
def test_self_intersecting_polygons_are_refused(vertices, why):
    with pytest.raises(ConfigError, match=why):
        bodies.body_particles(vertices, 0.01)


def test_body_input_errors():
    with pytest.raises(ConfigError, match="mass"):
        bodies.BodyMotion("b", 0.0)
    with pytest.raises(ConfigError, match="motion"):
        bodies.BodyMotion("b", 1.0, "wobbly")
    with pytest.raises(ConfigError, match="convex"):
        bodies.convex_ccw([(0, 0), (1, 0), (0.2, 0.2), (0, 1)])
    with pytest.raises(ConfigError, match="mass"):
        Simulation(load_config("wedge_entry", ["mass=-1", "motion=free"]))
    from jcmps.scenes import geometry
    from jcmps.scenes.slamming import place_bodies

    l0 = 0.01
    pos, kind = geometry.tank(0.5, 0.3, l0)
    args = (pos, kind, np.zeros(len(kind), np.int32), np.zeros_like(pos), l0)
    motion = bodies.BodyMotion("b", 1.0)
    with pytest.raises(ConfigError, match="tank walls"):  # a plate through the right wall
        place_bodies(*args, [(bodies.rectangle_vertices(0.3, 0.1, 0.25, 0.05), motion)])
    with pytest.raises(ConfigError, match="another body"):
        place_bodies(*args, [(bodies.rectangle_vertices(0.1, 0.1, 0.1, 0.05), motion),
                             (bodies.rectangle_vertices(0.15, 0.12, 0.1, 0.05), motion)])
    with pytest.raises(ConfigError, match="deadrise"):
        Simulation(load_config("wedge_entry", ["deadrise=85"]))


@pytest.mark.slow
def test_prescribed_motion_moves_body_particles_and_sensors(tmp_path):
    sim = Simulation(load_config("wedge_entry", ["l0=0.01", "run.t_end=0.003", "run.progress=false"]))
    start = np.asarray(sim.state.pos)
    on_body = np.asarray(sim.state.body) == 0
    res = sim.run(out=tmp_path / "w.h5")
    b = res.body("wedge")
    np.testing.assert_allclose(b["v"], -1.0)
    np.testing.assert_allclose(b["y"], -res.records.time, rtol=1e-9)
    moved = np.asarray(res.state.pos)[:, on_body] - start[:, on_body]
    np.testing.assert_allclose(moved[1], b["y"][-1], rtol=1e-9)
    np.testing.assert_allclose(moved[0], 0.0, atol=1e-15)
    with h5py.File(tmp_path / "w.h5") as f:
        np.testing.assert_allclose(f["bodies/wedge/y"][()], b["y"])
        np.testing.assert_allclose(f["bodies/wedge/fy"][()], b["fy"])
    assert np.all(b["fy"][-5:] > 0)  # the water pushes back on the entering wedge


def test_free_fall_in_void_follows_gravity_and_the_momentum_balance_closes():
    sim = Simulation(load_config("plate_drop", ["air=false", "l0=0.01", "gap=0.05", "speed=1", "run.t_end=0.004",
                                                "run.progress=false"]))
    res = sim.run()
    b = res.body("plate")
    np.testing.assert_allclose(b["v"], -1.0 - 9.81 * res.records.time, rtol=1e-12)
    np.testing.assert_allclose(b["fy"], 0.0, atol=1e-12)


@pytest.mark.slow
def test_plate_momentum_balance_through_an_impact():
    """M ΔV = Σ (M g + F) Δt over an impact in void (the recorded force is the one that moved the plate)."""
    from jcmps.validate import plate_run

    sim, res, stop, peak, balance = plate_run(False, 3.0, ["l0=0.01", "gap=0.02", "run.t_end=0.01"])
    assert stop is None
    b = res.body("plate")
    assert np.max(b["fy"]) > 1000 and b["v"][-1] > -3.0  # it hit the water and slowed down
    assert balance < 1e-9


def test_plate_cushion_region_holds_the_gas_under_the_plate():
    """The ``cushion`` region of the plate with air: the gas particles below the plate's lower face and above the
    still water, over its width (gap/l0 rows of B/l0 particles, give or take the lattice's edges)."""
    sim = Simulation(load_config("plate_drop", ["l0=0.01", "run.progress=false"]))
    (region,) = sim.setup.regions
    prm = sim.config.params
    pos, kind, phase = (np.asarray(a) for a in (sim.state.pos, sim.state.kind, sim.state.phase))
    inside = ((pos[0] >= region.x0) & (pos[0] <= region.x1) & (pos[1] >= region.y0) & (pos[1] <= region.y1)
              & (kind == 0))
    assert region.name == "cushion" and region.phase == 1  # the liquid's top rows inside the box do not count
    expect = (prm.plate_width / prm.l0) * (prm.gap / prm.l0)
    assert abs(int(np.sum(inside & (phase == 1))) - expect) <= prm.plate_width / prm.l0 + prm.gap / prm.l0 + 1
    assert not Simulation(load_config("plate_drop", ["air=false", "l0=0.01"])).setup.regions


def test_cushion_bound_energy_balance():
    mass, speed, gap, width, p_atm = 20.0, 3.0, 0.02, 0.2, 1.0e5
    h, p = cushion_bound(mass, speed, gap, width, p_atm, 1.4, 0.0)
    work = width * p_atm * (gap**1.4 * (h**-0.4 - gap**-0.4) / 0.4 - (gap - h))
    assert work == pytest.approx(0.5 * mass * speed**2, rel=1e-9)
    assert p == pytest.approx(p_atm * ((gap / h) ** 1.4 - 1), rel=1e-12)
    assert cushion_bound(mass, 2 * speed, gap, width, p_atm, 1.4, 0.0)[1] > p


@pytest.mark.slow
def test_a_floating_body_carries_its_weight_archimedes(monkeypatch):
    """A free rectangle with M = ρ B d released at its Archimedes draft d: over 0.3 s its mean fluid force is Mg
    within 5 % and it stays within l0 of the draft."""
    from dataclasses import dataclass

    from jcmps.config import Phase, RunOptions
    from jcmps.scenes import geometry
    from jcmps.scenes.base import REGISTRY, SceneSetup, SceneSpec, param
    from jcmps.scenes.slamming import place_bodies

    @dataclass(frozen=True)
    class FloatParams:
        l0: float = param(0.01, "spacing")
        draft: float = param(0.05, "draft")

    def build(p):
        width, depth, b, h = 0.5, 0.2, 0.2, 0.1
        walls = geometry.tank(width, 0.4, p.l0)
        water = geometry.fluid_block(0.0, 0.0, width, depth, p.l0)
        pos, kind = geometry.assemble([walls, water])
        mass = 1000.0 * b * p.draft
        verts = bodies.rectangle_vertices(0.5 * (width - b), depth - p.draft, b, h)
        pos, kind, phase, vel, body, normal = place_bodies(pos, kind, np.zeros(len(kind), np.int32),
                                                           np.zeros_like(pos), p.l0,
                                                           [(verts, bodies.BodyMotion("box", mass, "free"))])
        lower, upper = geometry.domain(width, 0.4, p.l0)
        return SceneSetup(pos=pos, kind=kind, phase=phase, vel=vel, l0=p.l0, phases=(Phase("water", 1000.0, 1e-6),),
                          probes=(), lower=lower, upper=upper, u_ref=math.sqrt(2 * 9.81 * depth), body=body,
                          normal=normal, bodies=(bodies.BodyMotion("box", mass, "free"),), scales={"mass": mass})

    monkeypatch.setitem(REGISTRY, "_floating_box", SceneSpec("_floating_box", FloatParams, build, RunOptions(t_end=0.3),
                                                              "test only"))
    sim = Simulation(load_config("_floating_box", ["run.progress=false"]))
    res = sim.run()
    b = res.body("box")
    late = res.records.time > 0.1
    weight = sim.setup.scales["mass"] * 9.81
    assert np.mean(b["fy"][late]) == pytest.approx(weight, rel=0.05)
    assert np.max(np.abs(b["y"])) < sim.setup.l0


@pytest.mark.slow
def test_wedge_entry_force_grows_like_the_similarity_solution():
    """Constant-speed entry (l0 = 1 cm, 20°): the force rate dF/dt/(ρV³) lies within [½ von Kármán, 1.5 Wagner]
    and the 2 l0 sensors see C_p within 30 % of Zhao & Faltinsen's C_pmax (the validation case reports the finer
    runs; its 10 mm face taps hold one or two wall particles at this l0, so they are not checked here, only that
    they read a positive load)."""
    from jcmps.validate import wedge_run

    r = wedge_run(20.0, 0.01)
    assert 0.5 * r["von_karman"] <= r["force_slope"] <= 1.5 * r["wagner"]
    assert r["cp_max_2l0_sensors"] == pytest.approx(r["cp_ref"], rel=0.3)
    assert len(r["cp_taps"]) == 3 and r["cp_max"] > 0
