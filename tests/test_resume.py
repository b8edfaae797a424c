"""Crash safety: a run killed with SIGKILL leaves a readable file marked partial, and resuming it gives the same
result as an uninterrupted run (bitwise: the state and the neighbour capacities are restored exactly)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from jcmps import io
from jcmps.config import ConfigError
from jcmps.simulation import resume

ARGS = ["dam_break_ko", "--no-progress", "--set", "run.t_end=0.05", "--set", "run.output_interval=0.005"]


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "jcmps.cli", "run", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def test_sigkill_then_resume_matches_an_uninterrupted_run(tmp_path):
    full, killed = tmp_path / "full.h5", tmp_path / "killed.h5"
    # one after the other: the second run and the resume find the compiled program in the session's cache
    ref = _cli(*ARGS, "--out", str(full))
    assert ref.wait(timeout=600) == 0, ref.stderr.read()
    victim = _cli(*ARGS, "--out", str(killed))
    # kill the second run once it has written a few snapshots (of 11; 164 steps in all)
    deadline = time.time() + 240
    while time.time() < deadline:
        time.sleep(0.5)
        try:
            if io.last_snapshot(killed)["step"] >= 50:
                break
        except (OSError, KeyError, ValueError):
            continue
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()

    partial = io.read(killed)  # readable after SIGKILL
    assert partial["attrs"]["status"] == "running"  # i.e. partial
    n_partial = len(partial["probes"]["sensor1"]["time"])
    assert 0 < n_partial < len(io.read(full)["probes"]["sensor1"]["time"])

    resume(killed, progress=False)
    a, b = io.read(full), io.read(killed)
    assert b["attrs"]["status"] == "complete"
    for name in ("sensor1", "front"):
        for key, values in a["probes"][name].items():
            np.testing.assert_array_equal(b["probes"][name][key], values)
    np.testing.assert_array_equal(b["snapshots"]["x"][-1], a["snapshots"]["x"][-1])
    np.testing.assert_array_equal(b["snapshots"]["p"][-1], a["snapshots"]["p"][-1])
    np.testing.assert_array_equal(b["solver"]["cg_iters"], a["solver"]["cg_iters"])


def test_resume_refuses_complete_or_missing_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        resume(tmp_path / "nope.h5")
    done = tmp_path / "done.h5"
    proc = _cli(*ARGS[:2], "--set", "run.t_end=0.01", *ARGS[4:], "--out", str(done))  # the programs of ARGS
    assert proc.wait(timeout=300) == 0
    with pytest.raises(ConfigError, match="already complete"):
        resume(done)
    with h5py.File(done, "r") as f:
        assert f["snapshots/cell_capacity"].shape == f["snapshots/time"].shape
