"""Every example scene loads and builds; the picture script runs a scene to a PNG, and draws a stopped run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from jcmps.simulation import Simulation, load_config

ROOT = Path(__file__).resolve().parents[1]
SCENES = sorted((ROOT / "examples").glob("*.toml"))


def test_there_is_an_example_scene_per_validation_case():
    from jcmps.validate import CASES

    scenes = {p.stem for p in SCENES}
    expected = {"hydrostatic": "hydrostatic", "dambreak_ko": "dam_break_ko", "dambreak_lobovsky": "dam_break_lobovsky",
                "piston": "piston", "gas_column": "gas_column", "liquid_impact": "liquid_impact",
                "wedge_wagner": "wedge_entry", "plate_cushion": "plate_drop_void", "two_layer": "two_layer"}
    assert set(expected) == set(CASES)
    assert set(expected.values()) <= scenes


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_example_scene_builds(path):
    if "[sweep]" in path.read_text():  # a sweep file: every member builds
        from jcmps import batch

        sweep = batch.load_sweep(path)
        sims = [batch.build_member(sweep, m) for m in sweep.members]
        assert len(sims) > 1
    else:
        sims = [Simulation(load_config(path))]
    for sim in sims:
        assert sim.n_fluid > 0 and sim.dt > 0
        lim = sim.limits()
        assert lim["courant"] <= sim.config.run.max_courant


def _picture(tmp_path, *args):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "picture.py"), *args], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


@pytest.mark.slow  # about 30 s: two small runs in subprocesses
def test_picture_script(tmp_path):
    info, _ = _picture(tmp_path, str(ROOT / "examples" / "dam_break_ko.toml"), "--set", "l0=0.0292",
                       "--set", "run.t_end=0.1", "--set", "run.output_interval=0.02", "--at", "peak:sensor1",
                       "--field", "speed", "--out", "ko.png")
    assert info["status"] == "complete" and info["snapshot"] is not None
    assert (tmp_path / "ko.png").stat().st_size > 5_000 and (tmp_path / "ko_probes.png").exists()
    assert (tmp_path / "ko.h5").exists() and (tmp_path / "ko.xmf").exists()
    # the plate with air (it may stop: the script then draws the last good state)
    info, err = _picture(tmp_path, str(ROOT / "examples" / "plate_drop_air.toml"), "--set", "l0=0.01",
                         "--field", "phase", "--out", "air.png")
    if info["status"] != "complete":
        assert info["stopped"].startswith("step ") and "run stopped" in err
    assert info["steps"] > 0 and (tmp_path / "air.png").stat().st_size > 5_000
