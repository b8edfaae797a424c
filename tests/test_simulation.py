"""End-to-end checks of the time loop: hydrostatics, conservation, capacities, warm start, output and bad input."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

import jcmps
from jcmps import io, neighbors
from jcmps.config import ConfigError
from jcmps.particles import DUMMY, FLUID, INACTIVE
from jcmps.simulation import Simulation, load_config, non_dummy_ranges
from jcmps.integrate import run_chunk


def _sim(scene="hydrostatic", *over):
    return Simulation(load_config(scene, ["run.progress=false", *over]))


@pytest.mark.slow  # the default tier's coarse tank (tests/test_validation_smoke.py) holds level, drift and volume
def test_hydrostatic_tank_stays_at_rest_and_conserves_volume():
    sim = _sim("hydrostatic", "run.t_end=0.25")
    res = sim.run()
    r = res.records
    assert np.all(r.n_fluid == r.n_fluid[0]), "fluid particles lost"
    assert np.all(np.abs(r.mean_n_ratio - 1) < 0.01), "interior number density left the 1 % band"
    assert r.max_speed.max() < 0.2
    # at rest: kinetic energy stays a tiny fraction of the potential energy released by a 1 mm sag
    mass = 1000 * 0.01**2 * r.n_fluid[0]
    assert r.kinetic_energy.max() < mass * 9.81 * 1e-3
    assert abs(r.potential_energy[-1] - r.potential_energy[0]) < mass * 9.81 * 1e-3
    rho_g = 1000 * 9.81
    for name, depth in (("bottom", 0.3), ("mid_depth", 0.15)):
        _, p = res.probe(name)
        late = p[len(p) // 2 :]
        assert abs(np.mean(late) / (rho_g * depth) - 1) < 0.04, name
    assert np.all(r.converged)


@pytest.mark.slow
def test_warm_start_starts_close_and_saves_iterations():
    """In a tank at rest the previous pressure leaves < 5 % of the right-hand side as initial residual, once the
    start-up transient is over (until about step 115 the initial residual grows to 0.6 as the column settles).
    Solved to the relative tolerance alone (``density_tol = 0``): with the default density tolerance the previous
    pressure is itself less converged and leaves about 7 %."""
    warm = _sim("hydrostatic", "run.t_end=0.08", "solver.density_tol=0").run()
    cold = _sim("hydrostatic", "run.t_end=0.08", "solver.warm_start=false", "solver.density_tol=0").run()
    assert np.median(warm.records.initial_residual[130:]) < 0.05
    assert np.all(cold.records.initial_residual == 1.0)
    assert np.mean(warm.records.cg_iters) < np.mean(cold.records.cg_iters)
    # the same solution within the solver tolerance
    p_w, p_c = np.asarray(warm.state.p), np.asarray(cold.state.p)
    assert np.max(np.abs(p_w - p_c)) < 1e-4 * np.max(np.abs(p_c))


@pytest.mark.slow  # the growth and redo are the default tier's: the overflow mid-run, below
def test_neighbour_overflow_grows_capacity_and_matches_roomy_run():
    """A run started with too small capacities grows them and redoes the chunk: the same as a roomy run to
    1e-12 (not bitwise: a wider neighbour list sums in another order)."""
    roomy = _sim("dam_break_ko", "run.t_end=0.02")
    ref = roomy.run()
    tight = _sim("dam_break_ko", "run.t_end=0.02")
    tight.model = tight.model.with_grid(tight.model.grid.with_capacity(cell_capacity=6, max_neighbors=12))
    res = tight.run()
    assert tight.model.grid.cell_capacity > 6 and tight.model.grid.max_neighbors > 12
    np.testing.assert_allclose(np.asarray(res.state.pos), np.asarray(ref.state.pos), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(res.state.p), np.asarray(ref.state.p), rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_capacity_overflow_mid_run_grows_and_matches_a_run_started_large():
    """Started with exactly the neighbour capacities its first step needs, the K&O dam break overflows later: the
    collapsing column packs more neighbours into a particle's disc than the lattice at rest. The overflowing chunk
    is redone with grown capacities; the result equals a run started with those capacities, positions to 1e-12 of
    the tank (not bitwise: a wider list sums in another order, and the CG solves carry that rounding on)."""
    over = ("run.t_end=0.05", "run.chunk_steps=20")
    tight = _sim("dam_break_ko", *over)
    _, first = run_chunk(tight.state, tight.physics, tight.model, 1)
    need = int(first.max_cell_count[0]), int(first.max_neighbors[0])
    tight.model = tight.model.with_grid(tight.model.grid.with_capacity(*need))
    res = tight.run()
    assert tight.capacity_log, "no overflow: the test no longer exercises the growth"
    assert tight.capacity_log[0]["step"] > 0, "the overflow must come mid-run, not in the first chunk"
    grown = tight.model.grid
    assert grown.max_neighbors > need[1]
    roomy = _sim("dam_break_ko", *over)
    roomy.model = roomy.model.with_grid(grown)
    ref = roomy.run()
    assert not roomy.capacity_log
    tank = tight.setup.upper[0] - tight.setup.lower[0]
    np.testing.assert_allclose(np.asarray(res.state.pos), np.asarray(ref.state.pos), rtol=0, atol=1e-12 * tank)
    p_ref = np.asarray(ref.state.p)  # pressures to 1e-9 of the field's scale (a near-surface one is a few Pa)
    np.testing.assert_allclose(np.asarray(res.state.p), p_ref, rtol=0, atol=1e-9 * np.max(np.abs(p_ref)))
    np.testing.assert_array_equal(res.records.n_fluid, ref.records.n_fluid)


def test_fluid_leaving_the_domain_is_deactivated_and_counted():
    sim = _sim("hydrostatic")
    s = sim.state
    kind = np.asarray(s.kind)
    i = int(np.nonzero(kind == FLUID)[0][-1])  # a top-row particle
    vel = s.vel.at[1, i].set(1.0e4)  # leaves through the top of the domain in one step
    s2, rec = run_chunk(s._replace(vel=vel), sim.physics, sim.model, 1)
    assert int(s2.kind[i]) == INACTIVE
    assert int(s2.n_left) == 1
    assert int(rec.n_fluid[0]) == int(np.sum(kind == FLUID)) - 1
    assert bool(neighbors.inside(s2.pos[:, :i], sim.model.grid).all())


def test_hdf5_output_layout(tmp_path):
    out = tmp_path / "db.h5"
    res = jcmps.run("dam_break_ko", out=out, progress=False, overrides={"run.t_end": 0.03, "run.output_interval": 0.01})
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "complete"
        cfg = tomllib.loads(f.attrs["config"])
        assert cfg["scene"] == "dam_break_ko" and cfg["run"]["t_end"] == 0.03
        assert f.attrs["version"] == jcmps.__version__
        assert f.attrs["steps"] == len(res.records.time)
        t = f["probes/sensor1/time"][()]
        p = f["probes/sensor1/pressure"][()]
        assert t.shape == p.shape == (len(res.records.time),)
        assert f["snapshots/x"].shape[1] == res.state.capacity
        assert f["snapshots/time"].shape[0] >= 3
    data = io.read(out)
    np.testing.assert_allclose(data["probes"]["front"]["x"], res.records.front)
    # the stored configuration reproduces the run's configuration
    assert load_config(cfg).to_dict() == res.config.to_dict()


@pytest.mark.parametrize(
    "over, needle",
    [
        (["l0=-0.01"], "params.l0"),
        (["l0=0.0"], "params.l0"),
        (["scheme.laplacien=hl"], "unknown key scheme.laplacien"),
        (["scheme.ecs=maybe"], "scheme.ecs"),
        (["run.dt=0.5"], "Courant"),
        (["cs=-3"], "params.cs"),
        (["column_height=0.004"], "params.column_height"),  # under half of l0 (off the lattice only snaps)
        (["solver.method=lu"], "solver.method"),
    ],
)
def test_bad_input_is_one_clear_error(over, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        Simulation(load_config("dam_break", over))


def test_bad_toml_files(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('scene = "dam_break"\n[params]\ncolumn_wdith = 0.5\n')
    with pytest.raises(ConfigError, match="unknown key params.column_wdith"):
        load_config(f)
    f.write_text('scene = "dam_break"\n[parms]\n')
    with pytest.raises(ConfigError, match="unknown top-level key 'parms'"):
        load_config(f)
    f.write_text('scene = "dam_break"\n[params\n')
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(f)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "no_such_scene"], "unknown scene 'no_such_scene'"),
        (["run", "dam_break", "--set", "l0=-1"], "params.l0 must be positive"),
        (["run", "dam_break", "--set", "scheme.foo=1"], "unknown key scheme.foo"),
        (["validate", "nope"], "unknown validation case"),
    ],
)
def test_cli_user_errors_exit_2_without_traceback(args, needle):
    proc = subprocess.run([sys.executable, "-m", "jcmps.cli", *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_cli_run_writes_h5_and_png(tmp_path):
    out = tmp_path / "run.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "jcmps.cli", "run", "dam_break_ko", "--out", str(out), "--no-progress",
         "--set", "run.t_end=0.02"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert out.exists() and out.with_suffix(".png").exists()
    assert '"status": "complete"' in proc.stdout


def test_state_layout_is_static():
    sim = _sim("dam_break_ko")
    s = sim.state
    assert s.pos.shape == (2, s.capacity) and s.pos.dtype == jnp.float64
    s2, _ = run_chunk(s, sim.physics, sim.model, 2)
    assert jnp.all(s2.kind[s.kind == INACTIVE] == INACTIVE)


def test_blow_up_is_detected_named_and_output_stops_at_last_good_chunk(tmp_path):
    """A time step 4x past the refusal limit (forced) blows up after a few steps; the run stops naming the step, the
    particle and the quantity, and the file holds every good step and no later one."""
    out = tmp_path / "blow.h5"
    cfg = load_config("dam_break_ko", ["run.progress=false", "run.t_end=0.5", "run.chunk_steps=5",
                                       "run.output_interval=0", "run.max_courant=10", "run.courant=2"])
    sim = Simulation(cfg)
    with pytest.raises(jcmps.SimulationError,
                       match=r"^step \d+: (fluid particle \d+ \(water\) (moves at|has number density)|non-finite .* particle \d+|"
                             r"the PPE did not converge \(relative residual)") as err:
        sim.run(out=out)
    failed_step = int(str(err.value).split(":")[0].split()[1])
    assert failed_step > 5, "the planted blow-up should come after the first chunk of 5 steps"
    good = err.value.result.records
    assert len(good.time) == failed_step - 1  # every step before the failing one, none after
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "failed"
        assert f.attrs["message"] == str(err.value)
        p = f["probes/sensor1/pressure"][()]
        assert len(p) == len(good.time) == len(f["solver/time"][()])
        np.testing.assert_allclose(f["solver/time"][-1], (failed_step - 1) * sim.dt, rtol=1e-9)
        assert np.all(np.isfinite(p))
        assert np.all(np.isfinite(f["solver/p_max"][()]))
        assert np.all(np.isfinite(f["snapshots/p"][()]))
        # the last snapshot is the last good chunk's end, before the failing step
        assert f["snapshots/step"][-1] < failed_step and f["snapshots/step"][-1] % 5 == 0


def _planted(mutate, *over):
    """A coarse tank at rest whose initial state ``mutate(state, i, j)`` spoils at fluid particles i, j."""
    sim = _sim("hydrostatic", "l0=0.02", "run.chunk_steps=5", "run.t_end=0.05", *over)
    fl = np.nonzero(np.asarray(sim.state.kind) == FLUID)[0]
    i, j = int(fl[len(fl) // 2]), int(fl[len(fl) // 2 + 1])
    sim.state = mutate(sim.state, i, j)
    return sim, i, j


def test_piled_up_particles_stop_the_run_naming_particle_and_density(tmp_path):
    """Particle i placed (1, 1) mm from j (l0 = 2 cm): its number density is 5.2 n0 at once."""
    sim, i, j = _planted(lambda s, i, j: s._replace(pos=s.pos.at[:, i].set(s.pos[:, j] + 0.001)))
    out = tmp_path / "pile.h5"
    with pytest.raises(jcmps.SimulationError,
                       match=rf"^step 1: fluid particle ({i}|{j}) \(water\) has number density n = [\d.]+ n_ref "
                             r"\(n0; .*\), above solver.max_n_ratio = 2.5") as err:
        sim.run(out=out)
    # n_i = w(r_ij) + (j's lattice neighbourhood less i's vacated site), r_ij = 1 mm * sqrt(2) = 0.0707 l0,
    # w(r) = re/r - 1 with re = 2.1 l0, n0 = 6.5397 (to rounding and the first step's motion)
    n = float(str(err.value).split("n = ")[1].split()[0])
    w = lambda r: 2.1 / r - 1  # noqa: E731
    assert n == pytest.approx((w(0.05 * 2**0.5) + 6.5397 - w(1.0)) / 6.5397, rel=0.03)
    assert len(err.value.result.records.time) == 0
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "failed" and len(f["solver/time"]) == 0
        assert list(f["snapshots/step"][()]) == [0]  # only the initial state was written


def test_non_finite_velocity_is_named_with_its_particle():
    sim, i, _ = _planted(lambda s, i, j: s._replace(vel=s.vel.at[0, i].set(np.nan)))
    with pytest.raises(jcmps.SimulationError, match=rf"^step 1: non-finite .*position.* \(first: particle {i} \(water\)\)"):
        sim.run()


def test_number_density_limits_are_checked_options():
    with pytest.raises(ConfigError, match=r"solver\.max_n_ratio"):
        load_config("hydrostatic", ["solver.max_n_ratio=0.5"])
    # a laxer limit lets the planted pile-up run on (the collision model and the PPE separate the pair)
    sim, _, _ = _planted(lambda s, i, j: s._replace(pos=s.pos.at[:, i].set(s.pos[:, j] + 0.001)),
                         "solver.max_n_ratio=100")
    res = sim.run()
    assert res.status == "complete" and res.records.n_ratio_max.max() > 2.5


def test_cli_validate_json_and_scenes_listing():
    import json

    from jcmps.scenes import REGISTRY

    proc = subprocess.run([sys.executable, "-m", "jcmps.cli", "validate", "gas_column", "--json",
                           "--set", "l0=0.005"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    for key in ("case", "metric", "value", "tolerance", "passed", "wall_s", "n_particles"):
        assert key in res
    assert res["case"] == "gas_column" and res["passed"] is True  # at l0 = 5 mm too (0.09 %, the smoke tier's figure)
    proc = subprocess.run([sys.executable, "-m", "jcmps.cli", "scenes"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    for name in REGISTRY:
        assert f"{name}:" in proc.stdout
    assert "l0 = " in proc.stdout


def test_run_ends_on_the_first_step_at_or_after_t_end():
    """A t_end that is not a whole number of chunks: the last chunk stops early (no overshoot), without compiling
    a shorter chunk, and the records equal a run made of one chunk to the same step."""
    chunked = _sim("hydrostatic", "run.t_end=0.0123", "run.chunk_steps=5")
    res = chunked.run()
    n_total = int(np.ceil(0.0123 / chunked.dt - 1e-9))
    assert len(res.records.time) == n_total == int(chunked.state.step)
    assert 0.0123 <= res.records.time[-1] < 0.0123 + chunked.dt
    whole = _sim("hydrostatic", "run.t_end=0.0123", f"run.chunk_steps={n_total}").run()
    np.testing.assert_allclose(res.records.probes, whole.records.probes, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.asarray(chunked.state.pos), np.asarray(whole.state.pos), rtol=0, atol=1e-12)


def test_a_second_run_call_continues_to_its_t_end():
    """run(t_end=a) then run(t_end=b) ends at b, on the same state as one run to b; a t_end already passed is an
    error, not an empty run."""
    twice = _sim("hydrostatic", "run.chunk_steps=5")
    first = twice.run(t_end=0.006)
    second = twice.run(t_end=0.0123)
    once = _sim("hydrostatic", "run.chunk_steps=5")
    whole = once.run(t_end=0.0123)
    assert int(twice.state.step) == int(once.state.step) == len(whole.records.time)
    assert len(first.records.time) + len(second.records.time) == len(whole.records.time)
    assert 0.0123 <= second.records.time[-1] < 0.0123 + twice.dt
    np.testing.assert_allclose(np.asarray(twice.state.pos), np.asarray(once.state.pos), rtol=0, atol=1e-12)
    with pytest.raises(ConfigError, match="not after"):
        twice.run(t_end=0.01)


def test_pair_rows_are_every_particle_but_the_dummies():
    """Model.pair_rows lists, as ranges, exactly the particles that are not dummies (the blocked pair passes skip
    the dummies' rows, which no PPE row, gradient or collision reads)."""
    assert non_dummy_ranges(np.array([0, 0, 2, 2, 1, 2, 0])) == ((0, 2), (4, 5), (6, 7))
    assert non_dummy_ranges(np.array([2, 2])) == ()  # no row to evaluate: map_rows then takes every row
    assert non_dummy_ranges(np.array([0, 1, 3])) == ()  # no dummy: every row
    sim = Simulation(load_config("hydrostatic", ["l0=0.05", "run.progress=false"]))
    kind = np.asarray(sim.state.kind)
    listed = np.zeros(kind.shape, bool)
    for a, b in sim.model.pair_rows:
        listed[a:b] = True
    np.testing.assert_array_equal(listed, kind != DUMMY)
    assert np.any(kind == DUMMY)
