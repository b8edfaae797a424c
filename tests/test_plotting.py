"""Pictures of a run file: snapshot fields, animation frames, and the errors for bad input."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import jcmps
from jcmps import cli, plotting
from jcmps.particles import FLUID


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    """A K&O dam break at L/5 (282 particles), a snapshot every 10 ms."""
    out = tmp_path_factory.mktemp("plot") / "ko.h5"
    jcmps.run("dam_break_ko", out=out, progress=False,
              overrides={"l0": 0.0292, "run.t_end": 0.05, "run.output_interval": 0.01})
    return out


def test_field_values_are_the_snapshot_fields(run_file):
    snap = plotting.read_snapshot(run_file, -1)
    with h5py.File(run_file, "r") as f:
        u, v, p = (f[f"snapshots/{k}"][-1] for k in ("u", "v", "p"))
        assert snap["time"] == f["snapshots/time"][-1] and snap["index"] == f["snapshots/time"].shape[0] - 1
    np.testing.assert_allclose(plotting.field_values(snap, "speed"), np.sqrt(u**2 + v**2), rtol=1e-14, atol=0)
    np.testing.assert_array_equal(plotting.field_values(snap, "p"), p / 1e3)
    assert set(np.unique(plotting.field_values(snap, "phase")[snap["kind"] == FLUID])) == {0}
    assert snap["phase_names"] == ["water"] and snap["l0"] == pytest.approx(0.0292)
    # the falling column moves: speeds are positive somewhere, and the pressure is hydrostatic-sized (kPa)
    fluid = snap["kind"] == FLUID
    assert plotting.field_values(snap, "speed")[fluid].max() > 0.5
    assert 0.5 < plotting.field_values(snap, "p")[fluid].max() < 20


def test_bad_field_and_bad_index_are_config_errors(run_file, tmp_path, capsys):
    with pytest.raises(jcmps.ConfigError, match="fields: p, phase, speed"):
        plotting.snapshot(run_file, tmp_path / "x.png", field="pressure")
    with pytest.raises(jcmps.ConfigError, match="fields: p, phase, speed"):
        plotting.animate(run_file, tmp_path / "frames", field="vorticity")
    n = plotting.snapshot_count(run_file)
    with pytest.raises(jcmps.ConfigError, match=f"has {n} snapshots"):
        plotting.read_snapshot(run_file, n)
    with pytest.raises(jcmps.ConfigError, match="does not exist"):
        plotting.read_snapshot(tmp_path / "missing.h5")
    assert cli.main(["plot", str(run_file), "--field", "pressure"]) == 2
    assert "fields: p, phase, speed" in capsys.readouterr().err
    assert cli.main(["animate", str(run_file), "--out", str(tmp_path / "f"), "--field", "bad"]) == 2
    assert not (tmp_path / "f").exists()


def test_animation_writes_one_frame_per_snapshot(run_file, tmp_path):
    res = plotting.animate(run_file, tmp_path / "frames", field="speed", mp4=False)
    n = plotting.snapshot_count(run_file)
    assert n > 2  # the initial state, one per 10 ms, the final state
    frames = sorted((tmp_path / "frames").glob("frame_*.png"))
    assert len(res["frames"]) == len(frames) == n
    assert res["mp4"] is None


def test_cli_plot_and_animate(run_file, tmp_path, capsys):
    out = tmp_path / "snap.png"
    assert cli.main(["plot", str(run_file), "--field", "phase", "--snapshot", "2", "--out", str(out)]) == 0
    assert out.stat().st_size > 5_000
    assert '"snapshot": 2' in capsys.readouterr().out
    assert cli.main(["animate", str(run_file), "--out", str(tmp_path / "a"), "--no-mp4"]) == 0
    assert len(list((tmp_path / "a").glob("frame_*.png"))) == plotting.snapshot_count(run_file)


def test_probe_against_a_reference_band(tmp_path):
    t = np.linspace(0, 1, 50)
    path = plotting.probe_vs_reference(t, np.sin(t), tmp_path / "ref.png", reference=(t, np.sin(t), "ref"),
                                       band=(t, np.sin(t) - 0.1, np.sin(t) + 0.1, "band"))
    assert path.stat().st_size > 5_000


def test_zoom_keeps_the_window(run_file, tmp_path, capsys):
    snap = plotting.read_snapshot(run_file, 0)
    crop = plotting._crop(snap, (0.0, 0.1, 0.0, 0.1))
    assert 0 < len(crop["x"]) < len(snap["x"])
    assert crop["x"].min() >= 0 and crop["x"].max() <= 0.1 and crop["y"].max() <= 0.1
    assert len(crop["p"]) == len(crop["kind"]) == len(crop["x"])
    with pytest.raises(jcmps.ConfigError, match="x0 < x1"):
        plotting.snapshot(run_file, tmp_path / "z.png", zoom=(0.1, 0.0, 0.0, 0.1))
    assert cli.main(["plot", str(run_file), "--zoom", "0:0.1:0", "--out", str(tmp_path / "z.png")]) == 2
    assert "X0:X1:Y0:Y1" in capsys.readouterr().err
    assert cli.main(["plot", str(run_file), "--zoom", "0:0.1:0:0.1", "--out", str(tmp_path / "z.png")]) == 0
