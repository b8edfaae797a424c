"""Batch runs (jcmps.batch, jcmps sweep): sweep files, grouping, and a sharded batch against member-by-member runs."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jcmps  # noqa: F401
from jcmps import batch, cli
from jcmps.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]

# 5 members of a 287-particle piston (padded to 6 on 2 devices): two sound speeds and speeds, a member known to
# blow up (10 m/s onto the 5 cm gas layer at the base Δt: a liquid particle at 430 m/s at step 7), a shorter run
# (12 of 24 steps) and one with half the time step (48 steps): different step counts in one program
PISTON_RUN = """
scene = "piston"
[params]
l0 = 0.01
[run]
t_end = 0.0045
chunk_steps = 12
progress = false
"""
SWEEP = PISTON_RUN + """[sweep]
list = [
  { initial_speed = 0.05, cs_gas = 340.0 },
  { initial_speed = 0.02, cs_gas = 200.0 },
  { initial_speed = 10.0 },
  { initial_speed = 0.05, "run.t_end" = 0.0022 },
  { "params.steps_per_period" = 400.0 },
]
"""


def test_grid_is_the_cartesian_product_and_dotted_keys_flatten():
    members = batch.members_from({"grid": {"cs_gas": [200.0, 340.0], "params": {"v0": [0.01, 0.02, 0.03]}}})
    assert [m.values for m in members[:4]] == [
        {"cs_gas": 200.0, "params.v0": 0.01}, {"cs_gas": 200.0, "params.v0": 0.02},
        {"cs_gas": 200.0, "params.v0": 0.03}, {"cs_gas": 340.0, "params.v0": 0.01}]
    assert len(members) == 6 and [m.index for m in members] == list(range(6))
    listed = batch.members_from({"list": [{"cs_gas": 200.0}, {"params.v0": 0.1, "initial_speed": 0.2}]})
    assert listed[1].physics == {"initial_speed": 0.2} and listed[1].overrides == ["params.v0=0.1"]


def test_members_get_their_physics_through_the_rollout_mapping():
    sweep = batch.load_sweep({"scene": "piston", "params": {"l0": 0.01},
                              "sweep": {"list": [{"cs_gas": 250.0, "initial_speed": 0.2}]}})
    sim = batch.build_member(sweep, sweep.members[0])
    base = jcmps.Simulation(jcmps.load_config({"scene": "piston", "params": {"l0": 0.01}}))
    fluid = np.asarray(sim.state.kind) == 0
    assert float(sim.physics.cs[1]) == 250.0 and float(sim.physics.cs[0]) == float(base.physics.cs[0])
    assert np.max(np.hypot(*np.asarray(sim.state.vel)[:, fluid])) == pytest.approx(0.2, rel=1e-14)
    assert sim.dt == base.dt  # a physics value keeps the scene's time step


@pytest.mark.parametrize("sweep, field", [
    ({}, "[sweep]"),
    ({"grid": {"cs_gas": [1.0]}, "list": [{"cs_gas": 1.0}]}, "exactly one of grid"),
    ({"grid": {"cs_gas": []}}, "sweep.grid.cs_gas"),
    ({"grid": {"cs_gas": 340.0}}, "sweep.grid.cs_gas"),
    ({"grid": {"v0": [0.1]}}, "'v0'"),
    ({"grid": {"bogus.v0": [0.1]}}, "'bogus'"),
    ({"grid": {"cs_gas": [-1.0]}}, "cs_gas must be positive"),
    ({"grid": {"initial_speed": ["fast"]}}, "initial_speed must be a finite number"),
    ({"list": [{"cs_gas": 300.0}, 5]}, "sweep.list[1]"),
    ({"list": []}, "sweep.list"),
    ({"zip": {}}, "sweep.zip"),
    ({"grid": {"params.nonsense": [1.0]}}, "params.nonsense"),
    ({"grid": {"params.l0": [0.01, -0.01]}}, "params.l0"),
    ({"grid": {"nu_liquid": [1e3]}}, "viscous limit"),
])
def test_bad_sweeps_name_the_field(sweep, field):
    doc = {"scene": "piston", "params": {"l0": 0.01}, "sweep": sweep}
    with pytest.raises(ConfigError, match=re.escape(field)):
        s = batch.load_sweep(doc)
        batch.plan(s)


def test_bad_sweep_file_exits_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('scene = "piston"\n[sweep]\ngrid = { cs_gass = [1.0] }\n')
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "cs_gass" in capsys.readouterr().err
    assert cli.main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2


def test_groups_follow_the_compiled_program():
    # a free-falling plate's release speed is state (one program); a prescribed wedge's speed table is compiled
    # into the model, and l0 changes the geometry: separate programs, named in split_by
    plate = batch.load_sweep({"scene": "plate_drop", "params": {"l0": 0.01, "air": False},
                              "sweep": {"grid": {"params.speed": [2.0, 3.0]}}})
    assert batch.plan(plate) == ([[0, 1]], [])
    wedge = batch.load_sweep({"scene": "wedge_entry", "params": {"l0": 0.01},
                              "sweep": {"grid": {"params.speed": [1.0, 2.0]}}})
    assert batch.plan(wedge) == ([[0], [1]], ["params.speed"])
    piston = batch.load_sweep({"scene": "piston", "sweep": {"grid": {"params.l0": [0.01, 0.005],
                                                                      "cs_gas": [200.0, 340.0]}}})
    assert batch.plan(piston) == ([[0, 1], [2, 3]], ["params.l0"])


@pytest.fixture(scope="module")
def sharded(tmp_path_factory):
    """The sweep above through ``jcmps sweep`` on 2 host devices, and member by member (a subprocess: the device
    count must be set before jax is imported)."""
    d = tmp_path_factory.mktemp("sharded")
    (d / "sweep.toml").write_text(SWEEP)
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, str(ROOT / "tests" / "sharded_batch.py"), str(d / "sweep.toml"), str(d)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1]), d


@pytest.mark.slow
def test_sharded_batch_equals_member_by_member_runs(sharded):
    res, _ = sharded
    assert res["rc"] == 0 and res["devices"] == 2 and res["summary"]["devices"] == 2
    # one program for the batch; the unstable member (initial_speed 10) crowds particles before it fails, 54
    # neighbours against the default list width of 37, so the batch may grow the list once (recompile)
    assert res["summary"]["groups"] == 1 and res["summary"]["compilations"] <= 2
    for m in res["members"]:
        assert m["steps"] == m["ref_steps"], m
        assert m["max_diff"] < 1e-12, m  # every probe, solver record and snapshot value
    steps = [m["steps"] for m in res["members"]]
    assert steps[0] == steps[1] == 24 and steps[3] == 12 and steps[4] == 48  # own step counts, masked


def test_unstable_member_fails_alone_with_its_cause(tmp_path):
    """Two members in one program on this process's device: the one that blows up (10 m/s onto the gas layer at
    the base Δt: a liquid particle at 430 m/s at step 7) fails at the step and with the cause it has when run alone,
    frozen at its last good state; the other completes (the five-member sweep on two devices, against each member
    run alone, is the slow tier's, below). At 3 m/s the gas used to pile up at step 22; since the pile-up check
    reads a gas against its EOS density that member completes."""
    path = tmp_path / "sweep.toml"
    path.write_text(PISTON_RUN + "[sweep]\nlist = [{ initial_speed = 0.05, cs_gas = 340.0 }, { initial_speed = 10.0 }]\n")
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "batch")]) == 0
    index = json.loads((tmp_path / "batch" / "sweep.json").read_text())
    members = index["members_table"]
    assert [m["status"] for m in members] == ["complete", "failed"]
    assert index["failed"] == 1 and index["complete"] == 1 and index["groups"] == 1
    bad = members[1]
    # the step and cause of the member run alone (step 7, the speed: the slow tier's sharded sweep compares with
    # that run itself)
    assert bad["message"].startswith("step 7: ") and "moves at" in bad["message"] and bad["steps"] == 6
    import h5py

    with h5py.File(tmp_path / "batch" / bad["file"], "r") as f:
        assert f.attrs["status"] == "failed" and f.attrs["message"] == bad["message"]
        assert f.attrs["sweep.initial_speed"] == 10.0
        assert np.all(np.isfinite(f["snapshots/p"][()]))  # frozen at its last good state: no NaN written
        assert f["solver/time"].shape[0] == 6


@pytest.mark.slow
def test_unstable_member_of_the_sharded_sweep_fails_alone_with_its_cause(sharded):
    res, d = sharded
    members = res["members"]
    assert [m["status"] for m in members] == ["complete", "complete", "failed", "complete", "complete"]
    bad = members[2]
    assert bad["ref_status"] == "failed"
    # the same step and cause as the member run alone; the particle named may be its mirror image (the piston is
    # symmetric, and the two hold the same n to 1e-14)
    strip = lambda s: re.sub(r"particle \d+", "particle #", s)  # noqa: E731
    assert bad["message"].startswith("step 7: ") and strip(bad["message"]) == strip(bad["ref_message"])
    assert "moves at" in bad["message"] and bad["steps"] == 6
    index = json.loads((d / "batch" / "sweep.json").read_text())
    assert index["failed"] == 1 and index["complete"] == 4
    import h5py

    with h5py.File(d / "batch" / bad["file"], "r") as f:
        assert f.attrs["status"] == "failed" and f.attrs["message"] == bad["message"]
        assert f.attrs["sweep.initial_speed"] == 10.0
        assert np.all(np.isfinite(f["snapshots/p"][()]))  # frozen at its last good state: no NaN written
        assert f["solver/time"].shape[0] == 6


@pytest.mark.slow
def test_two_processes_with_jax_distributed(tmp_path):
    """Two processes on this machine (one CPU device each) joined by jax.distributed run one batch; together they
    write every member, equal to the members run one by one."""
    import socket

    import h5py

    sweep = tmp_path / "sweep.toml"
    sweep.write_text('scene = "piston"\n[params]\nl0 = 0.01\n[run]\nt_end = 0.0022\nprogress = false\n'
                     '[sweep]\ngrid = { cs_gas = [200.0, 340.0], initial_speed = [0.01, 0.05] }\n')
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=1", "PYTHONPATH": str(ROOT)}
    out = tmp_path / "out"
    procs = [subprocess.Popen([sys.executable, "-m", "jcmps", "sweep", str(sweep), "--out", str(out), "--coordinator",
                               f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(k)],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    summaries = [json.loads(o[0].strip().splitlines()[-1]) for o in outs]
    assert all(s["processes"] == 2 and s["devices"] == 2 and s["compilations"] == 1 for s in summaries)
    held = [json.loads((out / f"sweep.p{k}.json").read_text())["members_table"] for k in range(2)]
    assert sorted(r["index"] for rows in held for r in rows) == [0, 1, 2, 3] and all(held)
    ref = batch.run_sequential(batch.load_sweep(sweep))
    for rows in held:
        for r in rows:
            with h5py.File(out / r["file"], "r") as f:
                p = f["probes/bottom/pressure"][()]
                assert f.attrs["status"] == "complete"
            t, q = ref.results[r["index"]].probe("bottom")
            assert p.shape == q.shape and np.max(np.abs(p - q)) <= 1e-12 * np.max(np.abs(q))


@pytest.mark.slow
def test_capacity_overflow_grows_for_all_members(monkeypatch):
    """Neighbour capacities far too small: the batch grows them for every member and redoes the chunk (one more
    compilation each time), and still equals the members run one by one (which grow theirs alone)."""
    import functools

    from jcmps import neighbors, simulation

    monkeypatch.setattr(simulation.neighbors, "make_grid", functools.partial(neighbors.make_grid, margin=0.35))
    sweep = batch.load_sweep({"scene": "piston", "params": {"l0": 0.01}, "run": {"t_end": 0.0022},
                              "sweep": {"list": [{"initial_speed": 0.05}, {"initial_speed": 0.02, "cs_gas": 200.0}]}})
    res = batch.run_sweep(sweep)
    ref = batch.run_sequential(sweep)
    assert res.compilations >= 2
    for a, b in zip(res.results, ref.results):
        assert a.status == b.status == "complete"
        scale = np.abs(b.records.probes).max()
        np.testing.assert_allclose(a.records.probes, b.records.probes, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(np.asarray(a.state.pos), np.asarray(b.state.pos), rtol=0, atol=1e-14)


@pytest.mark.slow
def test_adaptive_step_members_end_on_time_and_retry_as_alone():
    """With the adaptive step and step retries (``run.adaptive_dt``, ``run.step_retries``) a member's step
    count is not known in advance: each ends on the first step at or after t_end − Δt/2, as ``Simulation.run``
    does. The piston at 0.05 m/s keeps the full step (8 steps to 1.5 ms); at 1 m/s, with a retry displacement of
    0.01 l0, every step is rejected twice and kept at Δt/4 (30 steps). Batch and member-by-member runs agree to
    rounding."""
    sweep = batch.load_sweep({
        "scene": "piston", "params": {"l0": 0.01}, "run": {"t_end": 0.0015, "chunk_steps": 12, "progress": False,
                                                          "adaptive_dt": 0.2, "step_retries": 2,
                                                          "retry_displacement": 0.01},
        "sweep": {"list": [{"initial_speed": 0.05}, {"initial_speed": 1.0}]}})
    batched, alone = batch.run_sweep(sweep), batch.run_sequential(sweep)
    slow, fast = batched.results
    assert len(slow.records.time) == 8 and np.all(slow.records.dt_ratio == 1.0)
    assert len(fast.records.time) == 30 and np.all(fast.records.dt_ratio == 0.25)
    for a, b in zip(batched.results, alone.results):
        assert a.status == b.status == "complete"
        stop, last = 0.0015 - 0.5 * a.dt, float(a.records.dt_ratio[-1]) * a.dt
        assert stop <= float(a.records.time[-1]) < stop + last
        assert len(a.records.time) == len(b.records.time)
        np.testing.assert_allclose(a.records.probes, b.records.probes, rtol=1e-12,
                                   atol=1e-12 * float(np.max(np.abs(b.records.probes))))
        np.testing.assert_allclose(np.asarray(a.state.pos), np.asarray(b.state.pos), rtol=0, atol=1e-12)
