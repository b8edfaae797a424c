"""Every notebook in notebooks/ executes end to end in a Jupyter kernel (nbclient) at its small settings
(``JCMPS_NOTEBOOK_QUICK=1``), and what it writes is there and physically sensible."""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def test_the_notebooks_are_there_and_committed_without_outputs():
    nbformat = pytest.importorskip("nbformat")
    assert {p.stem for p in NOTEBOOKS} >= {"quickstart", "slamming", "calibrate", "sweep"}
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert code, path.name
        assert all(not c.outputs and c.execution_count is None for c in code), f"{path.name} has outputs"
        first = code[0].source
        assert "JCMPS_NOTEBOOK_QUICK" in first and "PRODUCTION = False" in first, path.name


def _execute(name: str, out: Path, monkeypatch) -> dict:
    """Run notebook ``name`` in a fresh kernel with the quick settings; return the JSON summary it writes."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    monkeypatch.setenv("JCMPS_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("JCMPS_NOTEBOOK_OUT", str(out))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # the kernel imports this checkout's package, whatever is installed
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(out)}})
    client.execute()  # raises CellExecutionError naming the failing cell
    printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert str(ROOT / "jcmps") in printed, "the kernel did not import this checkout's jcmps"
    return json.loads((out / f"{name}.json").read_text())


@pytest.mark.slow  # about 40 s: kernel start, compile, 500 steps at 608 particles, 32 frames
def test_quickstart_notebook(tmp_path, monkeypatch):
    s = _execute("quickstart", tmp_path, monkeypatch)
    assert s["mode"] == "quick" and s["status"] == "complete"
    # the front reaches sensor 1 near the measured time (t* = 2.45); the coarse quick run arrives a little late
    assert abs(s["t_impact_star"] - s["measured_t_impact_star"]) < 0.5, s
    assert (tmp_path / "quickstart.h5").exists() and (tmp_path / "quickstart.xmf").exists()
    for png in ("quickstart_impact_p.png", "quickstart_impact_speed.png", "quickstart_sensor1.png",
                "quickstart_sensor2.png"):
        assert (tmp_path / png).stat().st_size > 10_000, png
    with h5py.File(tmp_path / "quickstart.h5", "r") as f:
        n_snap = f["snapshots/time"].shape[0]
    assert s["frames"] == s["snapshots"] == n_snap
    assert len(list((tmp_path / "quickstart_frames").glob("frame_*.png"))) == n_snap


@pytest.mark.slow  # about 40 s: two plate drops at l0 = 1 cm
def test_slamming_notebook(tmp_path, monkeypatch):
    s = _execute("slamming", tmp_path, monkeypatch)
    assert s["void_status"] == "complete"
    # first contact in void is acoustic: the centre peak is of the order of rho_l c_l V (1.6 at l0 = 5 mm)
    assert 0.5 < s["void_peak_ratio"] < 3.0, s
    # with air: either the run completes, or it stopped with the blow-up check's message and kept its steps
    assert s["air_steps"] > 0
    if s["air_status"] != "complete":
        assert s["air_stop"].startswith("step "), s["air_stop"]
        with h5py.File(tmp_path / "plate_air.h5", "r") as f:
            assert f.attrs["status"] == "failed"
            assert f["probes/plate_0/pressure"].shape[0] == s["air_steps"]
    for png in ("plate_void_p.png", "plate_histories.png", "plate_air_phase.png", "plate_air_speed.png"):
        assert (tmp_path / png).stat().st_size > 10_000, png


@pytest.mark.slow  # about 1 minute: three rollouts compiled (gradient check, twin, coarse Lobovsky)
def test_calibration_notebook(tmp_path, monkeypatch):
    s = _execute("calibrate", tmp_path, monkeypatch)
    assert s["gradient_rel_error"] < 1e-4
    assert len(s["twin_loss"]) == 4 and s["twin_loss"][-1] < s["twin_loss"][0]
    with h5py.File(tmp_path / "twin_fit.h5", "r") as f:
        assert f["history/loss"].shape == (4,)
    assert (tmp_path / "lobovsky_fit.png").exists()


@pytest.mark.slow  # about 40 s: two plate drops in void
def test_sweep_notebook(tmp_path, monkeypatch):
    s = _execute("sweep", tmp_path, monkeypatch)
    rows = s["rows"]
    assert [r["speed"] for r in rows] == [2.0, 4.0] and all(r["status"] == "complete" for r in rows)
    # the acoustic peak grows with the impact speed
    assert rows[1]["peak_centre_pa"] > rows[0]["peak_centre_pa"] > 0
    assert (tmp_path / "sweep_peak_vs_speed.png").stat().st_size > 10_000
