"""Liquid and gas in one PPE: the piston frequency, the acoustic jump of a struck gas column, FDS and the gas ECS."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jcmps import multiphase as mp, neighbors, operators as ops
from jcmps.config import ConfigError
from jcmps.scenes.geometry import block
from jcmps.simulation import Simulation, load_config
from jcmps.validate import gas_column, oscillation_period


def _pairs(nx=16, ny=16, re=2.1):
    pos = jnp.asarray(block(0.0, 0.0, nx, ny, 1.0))
    grid = neighbors.make_grid((-1, -1), (nx + 1, ny + 1), 3.1, 1.0, 3.1)
    nl = neighbors.build(pos, jnp.ones(pos.shape[1], bool), grid, 3.1)
    return pos, ops.pair_geometry(pos, nl.idx)


def test_fds_is_exact_for_linear_density_and_leaves_pure_phases_alone():
    pos, pairs = _pairs()
    fluid = jnp.ones(pos.shape[1], bool)
    # a linear density field is reproduced exactly by the first-order fit (interior particles)
    rho_lin = 500.0 + 20.0 * pos[0] + 5.0 * pos[1]
    sm = mp.smoothed_density(pairs, rho_lin, fluid, 2.1)
    interior = (pos[0] > 3) & (pos[0] < 12) & (pos[1] > 3) & (pos[1] < 12)
    np.testing.assert_allclose(np.asarray(sm)[np.asarray(interior)], np.asarray(rho_lin)[np.asarray(interior)],
                               rtol=1e-10)
    # a sharp 1000:1.2 interface is smoothed within the neighbourhood only, and stays within the phase range
    rho_step = jnp.where(pos[1] < 8, 1000.0, 1.2)
    sm = np.asarray(mp.smoothed_density(pairs, rho_step, fluid, 2.1))
    y = np.asarray(pos[1])
    far = np.abs(y - 8) > 2.5
    np.testing.assert_array_equal(sm[far], np.asarray(rho_step)[far])
    near = np.abs(y - 8) < 1
    assert np.all((sm[near] > 1.2) & (sm[near] < 1000.0))
    assert sm.min() >= 1.2 and sm.max() <= 1000.0


def test_gas_ecs_band_is_inactive_inside_and_continuous_at_the_edges():
    pos, pairs = _pairs(8, 8)
    member = jnp.ones(pos.shape[1], bool)
    kappa = jnp.full(pos.shape[1], 1.0 / (1.2 * 340.0**2))
    p_old = jnp.full(pos.shape[1], 1000.0)
    n0 = 18.9764
    n_th = n0 * (1 + kappa[0] * 1000.0)
    bounds = jnp.array([0.01, 0.02])
    for n_val, expect in ((n_th, n_th), (n_th * 1.005, n_th * 1.005), (n_th * 1.05, n_th * 1.02),
                          (n_th * 0.95, n_th * 0.99)):
        ref = mp.ecs_band_reference(jnp.full(pos.shape[1], n_val), p_old, pairs, 2.1, member, lambda p: kappa * p, n0,
                                     bounds)
        assert float(ref[0]) == pytest.approx(float(expect), rel=1e-12)


@pytest.mark.slow  # the default tier's coarse piston (tests/test_validation_smoke.py) holds period and amplitude
def test_piston_period_matches_the_gas_spring():
    """omega^2 = rho_g Cs^2 / (rho_l h e0) within 3 % at e0/l0 = 20 (1:833 density ratio)."""
    sim = Simulation(load_config("piston", ["l0=0.0025", "v0=0.005", "run.t_end=0.12", "run.progress=false"]))
    res = sim.run()
    t, p = res.probe("gas")
    T = oscillation_period(t, p)
    assert abs(T / sim.setup.scales["period"] - 1) < 0.03
    # the pressure amplitude is rho_l h omega v0 (the liquid column's momentum against the spring)
    amp = 0.5 * (p.max() - p.min())
    prm = sim.config.params
    assert amp == pytest.approx(prm.rho_liquid * prm.liquid_height * sim.setup.scales["omega"] * prm.v0, rel=0.1)
    assert np.all(res.records.converged)
    _, area = res.phase_area("liquid")
    assert np.max(np.abs(area / area[0] - 1)) < 0.01


@pytest.mark.slow  # the same case, at the same l0, is the default tier's coarse gas column
def test_struck_gas_column_jump():
    res = gas_column()
    assert res["passed"], res


def test_multiphase_input_errors():
    with pytest.raises(ConfigError, match="params.cs_gas"):
        Simulation(load_config("piston", ["cs_gas=-1"]))
    with pytest.raises(ConfigError, match="params.rho_gas"):
        Simulation(load_config("piston", ["rho_gas=0"]))
    with pytest.raises(ConfigError, match="params.ecs_band_min"):
        Simulation(load_config("piston", ["ecs_band_min=-0.1"]))
    with pytest.raises(ConfigError, match="scheme.multiphase"):
        Simulation(load_config("piston", ["scheme.multiphase=false"]))


def test_hs_lattice_normalisation_gives_the_exact_divergence():
    """−(s/n0) Dn/Dt = ∇·u for a linear velocity field at an interior lattice particle (s = 0.808 at 3.1 l0)."""
    from jcmps.kernels import hs_lattice_scale, lattice_constants

    pos, pairs = _pairs(16, 16, 3.1)
    g = jnp.array([[0.3, -0.2], [0.5, 0.7]])  # ∇·u = 1.0
    vel = g @ pos
    dndt = ops.dndt_hs(pairs, vel, 3.1)
    i = 8 * 16 + 8
    s = hs_lattice_scale(3.1)
    n0 = lattice_constants(3.1).n0
    assert float(-s * dndt[i] / n0) == pytest.approx(1.0, rel=1e-12)
    assert s == pytest.approx(0.8079, abs=1e-4)
    # unscaled, the number density over-states the volumetric strain by 1/s = 1.238
    assert float(-dndt[i] / n0) == pytest.approx(1 / s, rel=1e-12)


def test_standard_gradient_splits_into_difference_and_offset():
    """p_j − p̂_i = (p_j − p_i) + (p_i − p̂_i): the multiphase split form adds up to the standard form."""
    pos, pairs = _pairs()
    rng = np.random.default_rng(3)
    p = jnp.asarray(rng.normal(size=pos.shape[1]))
    parts = [ops.gradient(p, pairs, 2.1, 6.0, form) for form in ("standard", "difference", "offset")]
    np.testing.assert_allclose(np.asarray(parts[0]), np.asarray(parts[1] + parts[2]), atol=1e-12)


def test_collision_shares_the_impulse_by_mass():
    """A head-on pair closer than the collision distance: momentum Σ m u is conserved, equal masses exchange the
    approach speed symmetrically, and a liquid particle struck by a gas particle barely changes."""
    from jcmps.scheme.stabilise import collide as _collide

    pos = jnp.array([[0.0, 0.4], [0.0, 0.0]])
    nl = jnp.array([[1, 2], [0, 2]])  # sentinel index 2 = no neighbour
    pairs = ops.pair_geometry(pos, nl)
    vel = jnp.array([[1.0, -1.0], [0.0, 0.0]])
    fluid = jnp.ones(2, bool)
    solid = jnp.zeros(2, bool)
    for mass in (jnp.array([1000.0, 1000.0]), jnp.array([1000.0, 1.2])):
        out = np.asarray(_collide(vel, pairs, fluid, solid, mass, 0.5, 0.2))
        m = np.asarray(mass)
        # Σ m u is 0 for equal masses: compare to rounding of the momenta involved, Σ m |u|
        np.testing.assert_allclose(m @ out[0], m @ np.asarray(vel[0]), rtol=1e-12,
                                   atol=1e-12 * float(m @ np.abs(np.asarray(vel[0]))))
        # the approach speed 2 is replaced by a separation of e·2
        assert out[0, 1] - out[0, 0] == pytest.approx(0.2 * 2.0)
    assert abs(out[0, 0] - 1.0) < 3e-3  # the liquid particle keeps its speed within 0.3 %


def test_dynamic_stabilisation_restores_the_pair_distance_and_follows_the_gas_spacing():
    """A head-on pair that the new velocities would bring to 0.3 apart is set back to exactly d, momentum
    conserved; with per-particle distances the pair takes their mean, and a gas particle's share is its EOS spacing
    l0/(1 + ε)."""
    from jcmps.scheme.stabilise import dynamic_stabilisation, gas_spacing

    pos = jnp.array([[0.0, 0.5], [0.0, 0.0]])
    pairs = ops.pair_geometry(pos, jnp.array([[1, 2], [0, 2]]))  # sentinel index 2 = no neighbour
    vel = jnp.array([[1.0, -1.0], [0.0, 0.0]])
    dt, fluid, solid = 0.1, jnp.ones(2, bool), jnp.zeros(2, bool)
    for mass, distance, expected in ((jnp.array([1.0, 1.0]), 0.8, 0.8),
                                     (jnp.array([1000.0, 1.2]), 0.8, 0.8),
                                     (jnp.array([1.0, 1.0]), jnp.array([0.8, 0.4]), 0.6)):
        moved = pos + dt * vel  # r' = r^k + Δt u
        du = np.asarray(dynamic_stabilisation(moved, vel, dt, pairs, fluid, solid, mass, distance)).T
        new = np.asarray(moved) + dt * du
        assert new[0, 1] - new[0, 0] == pytest.approx(expected, abs=1e-12)
        m = np.asarray(mass)
        assert m @ du[0] == pytest.approx(0.0, abs=1e-9 * m.sum())
    # a pair already farther apart than d is left alone
    du = dynamic_stabilisation(pos, jnp.zeros_like(vel), dt, pairs, fluid, solid, jnp.ones(2), 0.4)
    assert np.all(np.asarray(du) == 0.0)
    spacing = np.asarray(gas_spacing(jnp.array([0.25, 0.25, -0.2]), jnp.array([True, False, True])))
    np.testing.assert_allclose(spacing, [0.8, 1.0, 1.25], rtol=1e-12)


@pytest.mark.slow
def test_liquid_impact_without_gas_reaches_the_acoustic_pressure():
    """A compressible liquid body (c_l resolved by Δt) striking a wall: the centre wall peak within 25 % of ρ_l c_l V."""
    sim = Simulation(load_config("liquid_impact", ["gas=false", "run.progress=false"]))
    res = sim.run()
    peak = float(np.max(res.probe("wall_0")[1]))
    assert peak == pytest.approx(sim.setup.scales["acoustic"], rel=0.25)


@pytest.mark.slow  # the default tier reads the pocket's region through the liquid_impact smoke run's EOS error
def test_pocket_region_counts_its_gas_particles():
    sim = Simulation(load_config("liquid_impact", ["run.t_end=6e-5", "run.progress=false"]))
    res = sim.run()
    region = sim.setup.regions[0]
    pos, phase, kind = (np.asarray(a) for a in (res.state.pos, res.state.phase, res.state.kind))
    inside = ((kind == 0) & (phase == 1) & (pos[0] >= region.x0) & (pos[0] <= region.x1) & (pos[1] >= region.y0)
              & (pos[1] <= region.y1))
    _, count = res.region_count("pocket")
    assert count[-1] == inside.sum() > 20
    # the undisturbed lattice gas fills N l0²: its EOS pressure ρ_g c_g² (N l0²/A − 1) is about zero
    from jcmps.validate import pocket_eos

    prm = sim.config.params
    eos = pocket_eos(res, prm)
    assert abs(eos["pocket_eos_pa"]) < 0.01 * prm.rho_gas * prm.cs_gas**2


def test_volume_weighted_pocket_pressure_is_the_eos_of_the_summed_area():
    """Particles that each follow the linear EOS, p_i = ρ0 c² (l0²/A_i − 1), however unevenly strained: the region's
    volume-weighted mean Σ p_i A_i / Σ A_i is ρ0 c² (N l0²/ΣA − 1) exactly; the particle mean exceeds it by the
    strain's spread (Jensen: mean of 1/A_i above 1/mean A_i); particles outside the box or of another phase do
    not count."""
    from jcmps.probes import RegionProbe, region_values

    rng = np.random.default_rng(3)
    n, l0, bulk = 60, 0.004, 1.2 * 340.0**2
    pos = jnp.asarray(rng.uniform(0.0, 0.1, (2, n)))
    area = jnp.asarray(l0**2 / rng.uniform(1.0, 2.0, n))  # strains from 0 to 1: a pocket squeezed unevenly
    p = bulk * (l0**2 / area - 1.0)
    phase = jnp.asarray(rng.integers(0, 2, n), jnp.int32)
    region = RegionProbe("pocket", 0.02, 0.0, 0.08, 0.1, 1)
    mean_p, total, count, volume_p = np.asarray(region_values((region,), pos, p, area, phase, jnp.ones(n, bool))[0])
    inside = np.asarray((pos[0] >= 0.02) & (pos[0] <= 0.08) & (phase == 1))
    assert count == inside.sum() > 10
    assert total == pytest.approx(float(np.asarray(area)[inside].sum()), rel=1e-12)
    eos = bulk * (count * l0**2 / total - 1.0)
    assert volume_p == pytest.approx(eos, rel=1e-12)
    assert mean_p > 1.02 * eos


def test_closed_domain_compatibility_only_shifts_the_pressure_level():
    """Without a Dirichlet row the κ-weighted correction makes Σ S vanish, and the solution moves by a uniform
    constant (A·1 = κ/Δt²): every pressure difference, hence the flow, is unchanged."""
    from jcmps import ppe
    from jcmps.config import SolverOptions

    pos, pairs = _pairs(10, 10, 3.1)
    n = pos.shape[1]
    rng = np.random.default_rng(5)
    member = jnp.ones(n, bool)
    no_surface = jnp.zeros(n, bool)
    rho = jnp.where(pos[1] < 5, 1000.0, 1.2)
    kappa = jnp.where(pos[1] < 5, 0.0, 1.0 / (1.2 * 340.0**2))
    source = jnp.asarray(rng.normal(size=n))
    lap_w = ops.hl_weights(pairs, 3.1, 18.9764, 0.5386, member)
    dt = 1e-3
    opts = SolverOptions(tol=1e-12, max_iters=5000, density_tol=0.0)
    fixed = ppe.closed_domain_compatibility(source, kappa, member, no_surface)
    assert abs(float(jnp.sum(fixed))) < 1e-9 * float(jnp.sum(jnp.abs(source)))
    p = [ppe.solve(ppe.assemble(lap_w, pairs.j, member, no_surface, rho, kappa, source, jnp.zeros(n), dt, cc),
                   pairs.j, jnp.zeros(n), opts).p for cc in (False, True)]
    shift = np.asarray(p[1] - p[0])
    assert np.ptp(shift) < 1e-6 * np.ptp(np.asarray(p[0]))
    # with a Dirichlet row the source is left alone
    surface = jnp.zeros(n, bool).at[0].set(True)
    np.testing.assert_array_equal(np.asarray(ppe.closed_domain_compatibility(source, kappa, member, surface)),
                                  np.asarray(source))


def test_fickian_shift_vanishes_on_the_lattice_and_separates_crowded_particles():
    pos, pairs = _pairs(12, 12, 2.1)
    everyone = jnp.ones(pos.shape[1], bool)
    d = np.asarray(mp.shift(pairs, 2.1, 6.5397, 1.0, everyone, 0.01, 0.1))
    i = 6 * 12 + 6  # interior particle
    assert np.hypot(*d[:, i]) < 1e-12
    # move particle i towards its right-hand neighbour: its shift points back, away from it, and is capped
    moved = pos.at[0, i].add(0.3)
    grid = neighbors.make_grid((-1, -1), (13, 13), 3.1, 1.0, 3.1)
    pairs2 = ops.pair_geometry(moved, neighbors.build(moved, everyone, grid, 3.1).idx)
    d2 = np.asarray(mp.shift(pairs2, 2.1, 6.5397, 1.0, everyone, 0.01, 0.1))
    assert d2[0, i] < 0 and abs(d2[1, i]) < 1e-12
    assert np.hypot(*mp.shift(pairs2, 2.1, 6.5397, 1.0, everyone, 1.0, 0.1)[:, i]) == pytest.approx(0.1)


@pytest.mark.slow
def test_closed_two_layer_tank_holds_its_hydrostatic_pressure():
    """Gas over liquid in a closed tank (coarse l0 = 2 cm, 0.5 s): no blow-up, a constant gas level, bottom pressure
    above the level within 5 % of ρ_l g h_l + ρ_g g h_g (the single-phase tank's error at this spacing is 4.8 %)
    and a continuous pressure across the interface."""
    from jcmps.validate import two_layer

    res = two_layer(["l0=0.02", "run.t_end=0.5"])
    assert res["stopped"] is None
    assert res["value"] < 0.05
    assert res["interface_jump"] < 0.02
    assert res["gas_level_drift"] < 1e-3


@pytest.mark.slow
def test_two_layer_validation():
    from jcmps.validate import two_layer

    res = two_layer()
    assert res["passed"], res


def test_gas_band_from_gas_or_own_pressure_ignores_the_liquid_beside_it():
    # the lower half liquid at 5e5 Pa, the upper half gas at 1e3 Pa; a gas particle just above the interface is
    # compressed 5 % beyond its EOS point n0 (1 + κ_g p_g / s)
    pos, pairs = _pairs(8, 8)
    y = np.asarray(pos[1])
    gas = jnp.asarray(y > 4)
    member = jnp.ones(pos.shape[1], bool)
    kappa_g = 1.0 / (1.2 * 340.0**2)
    kappa = jnp.where(gas, kappa_g, 1.0 / (1000.0 * 100.0**2))
    p_old = jnp.where(gas, 1000.0, 5.0e5)
    n0, s = 18.9764, 0.808
    i = int(np.flatnonzero((y > 4) & (y < 5) & (np.asarray(pos[0]) > 3) & (np.asarray(pos[0]) < 4))[0])
    n_eos = n0 * (1 + kappa_g * 1000.0 / s)
    n = jnp.full(pos.shape[1], 1.05 * n_eos)
    bounds = jnp.array([0.0, 0.0])
    ref = {rule: float(mp.ecs_band_reference(n, p_old, pairs, 2.1, mp.band_members(rule, member, gas),
                                             lambda p: kappa * p, n0,
                                             bounds, s)[i])
           for rule in ("member", "gas", "self")}
    # with the liquid's pressure in the band, n_max = n0 (1 + κ_g p_l / s) ≫ n: no compensation at all
    assert ref["member"] == pytest.approx(1.05 * n_eos, rel=1e-12)
    assert ref["gas"] == pytest.approx(n_eos, rel=1e-12)
    assert ref["self"] == pytest.approx(n_eos, rel=1e-12)
    # the gas relaxation term: γ s (n − n_ref)/(n0 Δt) on gas rows, zero on the liquid and at the EOS point
    band = jnp.full(pos.shape[1], n_eos)
    term = np.asarray(mp.gas_relaxation(n, band, gas, n0, 1e-5, 0.1, s))
    assert term[i] == pytest.approx(0.1 * s * 0.05 * n_eos / (n0 * 1e-5), rel=1e-12)
    assert np.all(term[~np.asarray(gas)] == 0.0)
    assert np.all(np.asarray(mp.gas_relaxation(band, band, gas, n0, 1e-5, 0.1, s)) == 0.0)


def test_neighbourhood_strain_is_the_kernel_share_of_each_neighbours_strain():
    """ε̄ is ε itself in a uniform field, 0 far from a strained gas, ε deep inside it, and between the two at the
    interface (the pile-up check's reference for a liquid particle beside a squeezed gas)."""
    pos, pairs = _pairs()
    uniform = np.asarray(mp.neighbourhood_strain(pairs, 2.1, jnp.full(pos.shape[1], 0.3)))
    np.testing.assert_allclose(uniform, 0.3, rtol=1e-12)
    y = np.asarray(pos[1])
    gas = y > 8.0
    mean = np.asarray(mp.neighbourhood_strain(pairs, 2.1, jnp.where(jnp.asarray(gas), 0.5, 0.0)))
    assert np.all(mean[y < 5.0] == 0.0) and np.allclose(mean[y > 11.0], 0.5, rtol=1e-12)
    interface = (y > 7.0) & (y < 9.0)
    assert np.all((mean[interface] > 0.05) & (mean[interface] < 0.45))


def test_a_wall_beside_a_gas_is_a_dirichlet_row_only_where_it_is_sparse():
    """The same wall row (n = 0.94 n0, asymmetric) is a free-surface row beside void and an unknown beside a gas;
    beside a gas it is Dirichlet again once sparse (n < β_low n0). Fluid rows keep the threshold rule."""
    from types import SimpleNamespace

    from jcmps.config import Scheme
    from jcmps.scheme.surface import FreeSurface

    test = FreeSurface.of(Scheme(multiphase=True, surface_blend=False, surface_count=0.0, surface_pressure="zero"))
    n0 = 10.0
    model = SimpleNamespace(n0_n=n0)
    wall = jnp.array([True, True, True, False])
    masks = SimpleNamespace(member=jnp.ones(4, bool), wall=wall, gas=jnp.zeros(4, bool), fluid=~wall)
    geo = {"n_small": jnp.array([9.4, 9.4, 7.0, 9.4]), "asym": jnp.full(4, 0.3),
           "borders_gas": jnp.array([False, True, True, True])}
    surface = np.asarray(test(None, geo, masks, model))
    assert surface.tolist() == [True, False, True, True]
