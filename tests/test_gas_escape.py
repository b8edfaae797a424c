"""Options for liquid–gas flows in which gas escapes: XSPH advection of the gas and the adaptive time step."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jcmps import multiphase as mp, neighbors, operators as ops
from jcmps.config import ConfigError
from jcmps.scenes.geometry import block
from jcmps.simulation import Simulation, SimulationError, load_config
from jcmps.integrate import adaptive_time_step

N0 = 6.5397  # n0 at re = 2.1 l0 (lattice, l0 = 1)


def _lattice(nx=12, ny=12, jitter=0.0, seed=0):
    pos = np.asarray(block(0.0, 0.0, nx, ny, 1.0))
    pos = pos + jitter * np.random.default_rng(seed).uniform(-1, 1, pos.shape)
    pos = jnp.asarray(pos)
    grid = neighbors.make_grid((-1, -1), (nx + 1, ny + 1), 3.1, 1.0, 3.1)
    nl = neighbors.build(pos, jnp.ones(pos.shape[1], bool), grid, 3.1)
    return pos, ops.pair_geometry(pos, nl.idx)


def test_adaptive_time_step_is_the_courant_limit_between_its_bounds():
    fluid = jnp.array([True, True, False])
    vel = jnp.array([[1.0, -3.0, 500.0], [0.0, 4.0, 0.0]])  # fastest fluid particle 5 m/s (the wall is ignored)
    assert float(adaptive_time_step(vel, fluid, 1e-3, 0.01, 0.2, 0.01)) == pytest.approx(0.2 * 0.01 / 5.0)
    assert float(adaptive_time_step(vel, fluid, 1e-4, 0.01, 0.2, 0.01)) == pytest.approx(1e-4)  # slow: Δt_max
    assert float(adaptive_time_step(100 * vel, fluid, 1e-3, 0.01, 0.2, 0.1)) == pytest.approx(1e-4)  # the floor
    assert float(adaptive_time_step(0 * vel, fluid, 1e-3, 0.01, 0.2, 0.01)) == pytest.approx(1e-3)  # at rest


def test_adaptive_run_keeps_the_courant_number_and_reaches_t_end():
    """Piston pushed at 1 m/s (l0 = 1 cm, scene Δt = 0.13 ms, Courant 0.013): with adaptive_dt = 0.01 every step
    has max|u^k| Δt_k ≤ 0.01 l0, the recorded times are the sum of the steps, and the run stops on reaching
    t_end (the last chunk stops early)."""
    cfg = load_config("piston", ["l0=0.01", "params.v0=1.0", "params.liquid_height=0.05", "params.gas_thickness=0.05", "run.t_end=0.002",
                                 "run.output_interval=0", "run.adaptive_dt=0.01"])
    sim = Simulation(cfg)
    res = sim.run(progress=False)
    rec = res.records
    dt = np.asarray(rec.dt_ratio) * sim.dt
    assert dt.max() < sim.dt  # the limit is active
    t = np.asarray(rec.time)
    np.testing.assert_allclose(np.diff(t), dt[1:], rtol=1e-9)
    speed_before = np.concatenate([[1.0], np.asarray(rec.max_speed)[:-1]])
    assert np.all(speed_before * dt <= 0.01 * sim.setup.l0 * (1 + 1e-9))
    assert cfg.run.t_end - 0.5 * sim.dt <= t[-1] < cfg.run.t_end + 0.5 * sim.dt  # stops on reaching t_end


@pytest.mark.slow
def test_gas_speed_limit_slows_only_the_gas_particles_above_the_cap():
    """One step of the piston struck at 1 m/s, with and without a cap of M = 1e-4 (0.034 m/s at Cs_gas = 340 m/s):
    the same pressure and liquid velocities (the cap acts after the projection), and each gas velocity is the
    uncapped one times min(1, M Cs_gas/|u|): direction kept, speed at most the cap."""
    from jcmps.integrate import advance

    base = ["l0=0.01", "params.v0=1.0", "run.output_interval=0"]
    free = Simulation(load_config("piston", base))
    capped = Simulation(load_config("piston", base + ["scheme.gas_speed_limit=1e-4"]))
    s0, _ = advance(free.state, free.physics, free.model)
    s1, _ = advance(capped.state, capped.physics, capped.model)
    gas = (np.asarray(s0.phase) == 1) & (np.asarray(s0.kind) == 0)
    cap = 1e-4 * float(free.physics.cs[1])
    np.testing.assert_array_equal(np.asarray(s1.p), np.asarray(s0.p))
    np.testing.assert_array_equal(np.asarray(s1.vel)[:, ~gas], np.asarray(s0.vel)[:, ~gas])
    u0 = np.asarray(s0.vel)[:, gas]
    speed = np.hypot(*u0)
    assert (speed > cap).sum() > 10 and (speed < cap).sum() > 0  # the cap acts on some gas particles, not all
    np.testing.assert_allclose(np.asarray(s1.vel)[:, gas], u0 * np.minimum(1.0, cap / speed), rtol=1e-12, atol=0)
    with pytest.raises(ConfigError, match="scheme.gas_speed_limit"):
        load_config("piston", ["scheme.gas_speed_limit=-1"])


@pytest.mark.slow
def test_a_gas_particle_inside_a_wall_layer_leaves_the_fluid():
    """``scheme.drop_gas_in_walls``: a gas particle moved to 0.4 l0 from a dummy particle (inside the channel's
    wall layers) is deactivated in the next step and counted with the particles that left; no other particle changes
    kind; without the option it stays a fluid particle."""
    from jcmps.particles import DUMMY, FLUID, INACTIVE
    from jcmps.integrate import advance

    base = ["l0=0.01", "run.output_interval=0"]
    results = {}
    for on in (False, True):
        sim = Simulation(load_config("piston", base + [f"scheme.drop_gas_in_walls={str(on).lower()}"]))
        st = sim.state
        kind, phase, pos = np.asarray(st.kind), np.asarray(st.phase), np.asarray(st.pos)
        dummy = np.nonzero(kind == DUMMY)[0][0]
        gas = np.nonzero((kind == FLUID) & (phase == 1))[0][0]
        pos = pos.copy()
        pos[:, gas] = pos[:, dummy] + np.array([0.4 * sim.setup.l0, 0.0])
        st = st._replace(pos=jnp.asarray(pos))
        new, _ = advance(st, sim.physics, sim.model)
        results[on] = (np.asarray(new.kind), int(new.n_left), gas, kind)
    kind_off, left_off, gas, kind0 = results[False]
    kind_on, left_on, _, _ = results[True]
    assert kind_off[gas] == FLUID and left_off == 0
    assert kind_on[gas] == INACTIVE and left_on == 1
    others = np.arange(kind0.size) != gas
    np.testing.assert_array_equal(kind_on[others], kind0[others])


def test_gas_escape_options_reject_bad_values():
    for bad in ("run.adaptive_dt=2", "run.adaptive_dt_min=0", "scheme.gas_speed_limit=-1"):
        with pytest.raises(ConfigError):
            load_config("piston", [bad])


def test_mixture_compressibility_is_the_neighbourhood_average_at_the_interface_only():
    """Wood's κ̃: pure-phase particles keep κ0 exactly; across a flat interface κ̃ rises monotonically from the
    liquid's to the gas's value, strictly between the two on both sides of it."""
    pos, pairs = _lattice(12, 12)
    gas = np.asarray(pos[1]) >= 6.0
    k_l, k_g = 1e-7, 7.2e-6
    kappa0 = jnp.asarray(np.where(gas, k_g, k_l))
    k = np.asarray(mp.mixture_compressibility(pairs, kappa0, jnp.ones(pos.shape[1], bool), 2.1))
    y = np.asarray(pos[1])
    far = np.abs(y - 5.5) > 2.5
    assert np.array_equal(k[far], np.asarray(kappa0)[far])
    column = np.isclose(np.asarray(pos[0]), 6.0)
    order = np.argsort(y[column])
    kc = k[column][order]
    assert np.all(np.diff(kc) >= 0)
    at_interface = kc[(y[column][order] == 5.0) | (y[column][order] == 6.0)]
    assert np.all((at_interface > k_l) & (at_interface < k_g))


def test_expanded_gas_is_not_void_for_the_volume_weighted_surface_test():
    """Liquid lattice (spacing 1) under a gas stretched by 1.25 in y: the count test takes the liquid's top row for
    a free surface (n < 0.97 n0 and lopsided); weighting each gas neighbour by n0/n_j it is not, while the same
    row facing void still is."""
    liquid = np.asarray(block(0.0, 0.0, 16, 8, 1.0))
    gas = (np.asarray(block(0.0, 0.0, 16, 8, 1.0)) - [[0.0], [0.5]]) * [[1.0], [1.25]] + [[0.0], [8.75]]
    for with_gas in (True, False):
        pos = jnp.asarray(np.concatenate([liquid, gas], axis=1) if with_gas else liquid)
        is_gas = jnp.asarray(np.arange(pos.shape[1]) >= liquid.shape[1])
        grid = neighbors.make_grid((-1, -1), (17, 20), 3.1, 1.0, 3.1)
        nl = neighbors.build(pos, jnp.ones(pos.shape[1], bool), grid, 3.1)
        pairs = ops.pair_geometry(pos, nl.idx)
        everyone = jnp.ones(pos.shape[1], bool)
        n = ops.number_density(pairs, 2.1, everyone)
        nv, av = mp.volume_weighted_surface_terms(pairs, 2.1, N0, everyone, is_gas, n, 2.0)
        i = int(np.argmin(np.hypot(pos[0] - 8.5, pos[1] - 7.5)))  # liquid top row, mid-width
        count_says_surface = n[i] < 0.97 * N0 and ops.asymmetry(pairs, 2.1, N0, everyone)[i] > 0.1
        volume_says_surface = nv[i] < 0.97 * N0 and av[i] > 0.1
        if with_gas:
            assert bool(count_says_surface) and not bool(volume_says_surface)
        else:
            assert bool(volume_says_surface)


def _interface_lattice(nx=20, ny=18, compress_gas=1.0):
    """Liquid in y < 7, gas above (its rows spaced ``compress_gas`` apart in y), l0 = 1, neighbours at 3.1."""
    liquid = np.asarray(block(0.0, 0.0, nx, 7, 1.0))
    rows = int(round((ny - 7) / compress_gas))
    gas = np.asarray(block(0.0, 0.0, nx, rows, 1.0))
    gas = np.stack([gas[0], 7.0 + compress_gas * gas[1]])
    pos = jnp.asarray(np.concatenate([liquid, gas], axis=1))
    is_gas = jnp.asarray(np.r_[np.zeros(liquid.shape[1], bool), np.ones(gas.shape[1], bool)])
    grid = neighbors.make_grid((-1, -1), (nx + 1, ny + 1), 3.1, 1.0, 3.1)
    nl = neighbors.build(pos, jnp.ones(pos.shape[1], bool), grid, 3.1)
    return pos, ops.pair_geometry(pos, nl.idx), is_gas


def _inner(pos, lo, hi, margin=3.5):
    """Particles at least ``margin`` from the lattice's side edges, with lo <= y < hi."""
    x, y = np.asarray(pos[0]), np.asarray(pos[1])
    return (x >= margin) & (x <= x.max() - margin) & (y >= lo) & (y < hi)


def test_phase_source_is_zero_at_rest_and_for_a_rigid_liquid_whatever_the_gas_does():
    """Liquid rows: (Dn/Dt) over non-gas neighbours vanishes for any rigid motion of the liquid (translation and
    rotation: r_ij · u_ij = 0 for u_ij = ω × r_ij), whatever the gas's velocity, while the full HS sum reads the
    relative gas motion as compression; gas rows keep the full sum; at rest on the lattice n_vol = n = n0."""
    re, n0 = 3.1, 18.9764
    pos, pairs, gas = _interface_lattice()
    n = ops.number_density(pairs, re)
    liquid = ~gas
    npart = pos.shape[1]
    zero = jnp.zeros((2, npart))
    d_star, d_now, n_vol = mp.phase_source_terms(pairs, zero, zero, re, n0, None, gas, liquid, n)
    assert np.abs(np.asarray(d_star)).max() == 0.0 and np.abs(np.asarray(d_now)).max() == 0.0
    inner = _inner(pos, 3.5, 10.5, margin=6.5)  # neighbours with full neighbourhoods, both sides of the interface
    assert np.allclose(np.asarray(n_vol)[inner], n0, rtol=1e-4)
    assert np.allclose(np.asarray(n_vol)[inner], np.asarray(n)[inner], rtol=1e-6)
    # the liquid translates at 5 m/s and rotates at 2 rad/s about (7, 3); the gas has random velocities
    rng = np.random.default_rng(3)
    x, y = np.asarray(pos[0]) - 7.0, np.asarray(pos[1]) - 3.0
    rigid = np.stack([1.0 - 2.0 * y, -5.0 + 2.0 * x])
    u = np.where(np.asarray(gas)[None], rng.normal(size=(2, npart)), rigid)
    d_star, _, _ = mp.phase_source_terms(pairs, jnp.asarray(u), None, re, n0, None, gas, liquid, n)
    full = np.asarray(ops.dndt_hs(pairs, jnp.asarray(u), re))
    front = np.asarray(liquid) & _inner(pos, 5.5, 7.0)  # the liquid rows next to the gas
    assert np.abs(np.asarray(d_star)[np.asarray(liquid)]).max() < 1e-9 * np.abs(full).max()
    assert np.abs(full[front]).min() > 1e-3 * np.abs(full).max()  # the full sum does see the gas
    g = np.asarray(gas)
    assert np.allclose(np.asarray(d_star)[g], full[g], rtol=1e-12, atol=1e-12)


def test_phase_source_counts_a_compressed_gas_by_its_volume():
    """A gas compressed in y by 0.8 beside a liquid on the lattice: the full count n of a liquid row next to it
    rises (more gas particles within re), the volume-weighted n_vol = Σ_liq w + Σ_gas w n0/n_j stays far closer to
    n0; gas rows keep n."""
    re, n0 = 3.1, 18.9764
    pos, pairs, gas = _interface_lattice(compress_gas=0.8)
    n = ops.number_density(pairs, re)
    _, _, n_vol = mp.phase_source_terms(pairs, jnp.zeros((2, pos.shape[1])), None, re, n0, None, gas, ~gas, n)
    front = ~np.asarray(gas) & _inner(pos, 6.0, 7.0, margin=6.5)
    full_err = np.abs(np.asarray(n)[front] / n0 - 1)
    vol_err = np.abs(np.asarray(n_vol)[front] / n0 - 1)
    assert full_err.min() > 0.05
    assert vol_err.max() < 0.3 * full_err.min()
    g = np.asarray(gas)
    assert np.array_equal(np.asarray(n_vol)[g], np.asarray(n)[g])


@pytest.mark.slow
def test_phase_source_keeps_the_piston_gas_spring():
    """With liquid rows measuring their own phase (the gas rows still read the liquid piston's approach), the
    liquid piston on a gas layer keeps ω² = ρ_g Cs² / (ρ_l h e0) within 3 %. Its pressure amplitude is below
    ρ_l h ω v0: measured 0.82 of it at l0 = 5 mm and 0.84 at 2.5 mm (full sums: 0.94, 0.95), so the bound here is
    20 %: the impulsive start now sets the gas beside the liquid in motion through the gas's own (acoustic)
    response instead of a liquid-scale impulse, and part of the column's energy is lost there (not converging
    away with l0)."""
    from jcmps.validate import oscillation_period

    sim = Simulation(load_config("piston", ["l0=0.005", "v0=0.005", "run.t_end=0.12", "run.progress=false",
                                            "scheme.interface_source=phase"]))
    res = sim.run()
    t, p = res.probe("gas")
    assert abs(oscillation_period(t, p) / sim.setup.scales["period"] - 1) < 0.03
    prm = sim.config.params
    amp = 0.5 * (p.max() - p.min())
    assert amp == pytest.approx(prm.rho_liquid * prm.liquid_height * sim.setup.scales["omega"] * prm.v0, rel=0.2)


@pytest.mark.slow
def test_liquid_impact_with_gas_runs_through_and_its_pocket_follows_its_eos():
    """The liquid impact scene's scheme at l0 = 8 mm: with gas the run completes its 0.012 s (the front reaches
    the wall: the gap closes at gap/V = 8 ms), the no-gas peak is near ρ_l c_l V (500 kPa; measured 538 kPa), and
    the pocket's volume-mean pressure at its peak is within 10 % of the linear EOS at its measured area.

    Claims on an ensemble of three draws of c_l (relative 1e-5), since one run is a chaotic draw (README,
    "Findings"). Measured: every draw completes (1132-1202 steps), pocket +1.2 / +2.6 / +1.8 % (6-9 particles;
    before the gas rows kept κ_g and were pulled back to their EOS the pocket read about twice its EOS). The
    cushioning is not claimed here: the 8 mm film leaks, and the centre peaks with gas are 0.79 / 0.99 / 0.95 of
    the no-gas peak (at 4 mm 0.50 / 0.83 / 0.57, README "The pocket's equation of state")."""
    from jcmps.validate import pocket_eos

    base = ["l0=0.008", "run.progress=false"]
    no_gas = Simulation(load_config("liquid_impact", base + ["gas=false"]))
    res = no_gas.run()
    assert res.records.time[-1] > 0.99 * no_gas.config.run.t_end
    peak_no_gas = float(np.max(res.probe("wall_0")[1]))
    assert peak_no_gas == pytest.approx(no_gas.setup.scales["acoustic"], rel=0.25)
    errors, stops = [], []
    for cs in (100.0, 100.001, 99.999):
        sim = Simulation(load_config("liquid_impact", base + ["gas=true", f"params.cs_liquid={cs!r}"]))
        try:
            res = sim.run()
        except SimulationError as e:  # a numerical stop
            stops.append(str(e))
            continue
        assert res.records.time[-1] > 0.99 * sim.config.run.t_end
        errors.append(pocket_eos(res, sim.config.params)["pocket_eos_rel_error"])
    assert not stops, stops
    assert max(errors) < 0.10, errors


@pytest.mark.slow
def test_air_filled_dam_break_runs_its_second_and_loads_the_wall_like_the_experiment():
    """The ``dam_break_air`` scene at l0 = 2 cm (tank 1.62 m, a whole number of l0) and its own step (Courant 0.05):
    the run completes its 1 s through the impact on the far wall and the run-up; no water is lost, under 10 % of
    the air leaves (dropped where it crossed a wall layer, or out of the open top), the water's area stays within
    5 % (the n-based area of liquid particles beside gas), and the sensor-2 peak is within 25 % of the median peak
    of Lobovsky et al.'s repeated runs (1.87 ρgH).

    Measured: 5.2 % of the air lost, area +2.3 %, sensor 2 at 1.19 of the median. The run is chaotic, and its
    draws spread: at Courant 0.1 this test passed an earlier 5 % bound in CI (3.5 % measured when it was written),
    and the same commit lost 7.1 % in a later run on another machine. The bound on the air is there to catch a
    collapse (a displacement bound on the gas that kept the run going lost 63–76 % of the particles), not to rank
    draws. Without the gas shift the run stopped at t = 0.14 s (a
    gas particle kicked to 305 m/s)."""
    from jcmps import data

    try:
        band = data.lobovsky_sensor2_band()
    except data.DataMissing as e:
        pytest.fail(f"reference data missing: {e}")
    sim = Simulation(load_config("dam_break_air", ["l0=0.02", "tank_width=1.62", "run.progress=false",
                                                   "run.output_interval=0"]))
    res = sim.run()  # a numerical stop raises SimulationError and fails the test with its message
    assert res.records.time[-1] > 0.99 * sim.config.run.t_end
    liquid0, liquid1 = res.phase_count("liquid")[1][[0, -1]]
    gas0, gas1 = res.phase_count("gas")[1][[0, -1]]
    assert liquid1 == liquid0
    assert gas1 >= 0.90 * gas0, (gas0, gas1)
    area = res.phase_area("liquid")[1]
    assert abs(area[-1] / area[0] - 1) < 0.05
    prm = sim.config.params
    rho_g_h = prm.rho_liquid * prm.gravity * prm.column_height
    peak = float(np.max(res.probe("sensor2")[1])) / rho_g_h
    assert peak == pytest.approx(float(np.max(band[:, 2])), rel=0.25)


@pytest.mark.slow
def test_compressible_wall_rows_make_the_no_gas_impact_peak_independent_of_the_step():
    """The liquid impact in void at l0 = 8 mm, Δt and Δt/2: with rigid wall rows (κ = 0) the first-contact peak is a
    one-step spike that grows as Δt shrinks; with ``scheme.wall_kappa`` (the wall row takes the compressibility of
    the liquid in its kernel; the scene's scheme) it is the acoustic pulse, near ρ_l c_l V at both steps."""

    def peak(*extra):
        sim = Simulation(load_config("liquid_impact", ["l0=0.008", "gas=false", "run.progress=false", *extra]))
        res = sim.run()
        return float(np.max(res.probe("wall_0")[1])) / sim.setup.scales["acoustic"], sim.dt

    rigid, dt = peak("scheme.wall_kappa=false")
    rigid_half, _ = peak("scheme.wall_kappa=false", f"run.dt={dt / 2!r}")
    soft, _ = peak("scheme.wall_kappa=true")
    soft_half, _ = peak("scheme.wall_kappa=true", f"run.dt={dt / 2!r}")
    assert soft == pytest.approx(1.0, rel=0.25) and soft_half == pytest.approx(1.0, rel=0.25), (soft, soft_half)
    assert abs(soft_half / soft - 1) < 0.15, (soft, soft_half)
    assert rigid_half / rigid > 1 + 2 * abs(soft_half / soft - 1), (rigid, rigid_half, soft, soft_half)


def test_a_rejected_step_is_taken_again_with_half_the_step():
    """``run.step_retries``: the piston struck at 1 m/s with the adaptive step. With a retry displacement no step
    meets (1e-9 l0) every step is rejected and the kept one is ``step`` at Δt_k/2^m, m = step_retries (state and
    record to rounding, its dt_ratio 1/2^m); with one every step meets (1 l0) the first try is kept and equals
    ``step``. Bad settings are refused, naming the field."""
    from jcmps.integrate import advance, step_with_retries

    base = ["l0=0.01", "params.v0=1.0", "run.output_interval=0", "run.adaptive_dt=0.2"]
    for displacement, scale in ((1e-9, 0.25), (1.0, 1.0)):
        sim = Simulation(load_config("piston", base + ["run.step_retries=2",
                                                       f"run.retry_displacement={displacement}"]))
        kept, rec = step_with_retries(sim.state, sim.physics, sim.model)
        want, want_rec = advance(sim.state, sim.physics, sim.model, scale)
        assert float(rec.dt_ratio) == pytest.approx(float(want_rec.dt_ratio), rel=1e-14)
        for a, b in zip(_leaves(kept) + _leaves(rec), _leaves(want) + _leaves(want_rec)):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(b).max(initial=0))))
        assert float(rec.max_speed) * float(rec.dt_ratio) * float(sim.physics.dt) > 0  # the flow moves
    assert float(rec.dt_ratio) == 1.0  # the piston's first step is not limited by its speed
    with pytest.raises(ConfigError, match="run.step_retries"):
        load_config("piston", ["run.step_retries=2"])  # no adaptive step
    with pytest.raises(ConfigError, match="run.step_retries"):
        load_config("piston", base + ["run.step_retries=-1"])
    with pytest.raises(ConfigError, match="run.retry_displacement"):
        load_config("piston", base + ["run.step_retries=1", "run.retry_displacement=0"])


def _leaves(tree):
    import jax

    return [np.asarray(x) for x in jax.tree.leaves(tree)]
