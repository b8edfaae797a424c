"""The calibration notebook's code cells run end to end (quick mode: fewer steps and iterations)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "calibrate.ipynb"


@pytest.mark.slow  # about 1 minute: compiles three rollouts
def test_calibration_notebook_runs(tmp_path, monkeypatch):
    nb = json.loads(NOTEBOOK.read_text())
    cells = ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]
    assert len(cells) >= 4
    monkeypatch.setenv("JCMPS_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("JCMPS_NOTEBOOK_OUT", str(tmp_path))
    ns: dict = {}
    for k, src in enumerate(cells):
        exec(compile(src, f"{NOTEBOOK.name}[cell {k}]", "exec"), ns)
    assert ns["check"]["rel_error"] < 1e-4
    with h5py.File(tmp_path / "twin_fit.h5", "r") as f:
        assert f["history/loss"].shape == (4,)
    assert (tmp_path / "lobovsky_fit.png").exists()
