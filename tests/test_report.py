"""The accuracy (work-precision) and stability reports: table columns, outcomes with causes, peer points, PNGs.

The fast tests run the report machinery on a few tiny cases; the slow ones run both ``--quick`` reports through
the command line, as CI does.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from jcmps import report, validate
from jcmps.scenes.tanks import KO_L


def _csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_stability_table_records_outcomes_and_named_causes(tmp_path):
    def explode(sim):
        raise RuntimeError("planted crash")

    coarse = f"l0={KO_L / 10}"
    cases = [
        report.StabilityCase("tiny", "at rest", "hydrostatic", ("l0=0.02",), 40, report.hydrostatic_bound),
        report.StabilityCase("tiny", "Courant 6", "dam_break_ko", (coarse, "run.courant=6", "run.max_courant=10"),
                             60, report.acoustic_bound),
        report.StabilityCase("tiny", "refused", "dam_break_ko", (coarse, "run.courant=6"), 10, report.acoustic_bound),
        report.StabilityCase("tiny", "crash", "hydrostatic", ("l0=0.02",), 10, report.hydrostatic_bound, explode),
    ]
    rows = report.stability(cases=cases, out=tmp_path)
    rest, blow, refused, crash = rows
    # a tank at rest completes; its largest pressure is the bottom's rho g H (wall rows sit l0/2 deeper)
    assert rest["outcome"] == "completed" and rest["steps"] == 40
    assert 0.9 < rest["p_ratio"] < 1.3, rest
    assert rest["volume_error"] < 0.02 and rest["cg_iters_mean"] > 0
    # Courant 6 blows up: stopped with the solver's message naming the step, the particle and the quantity
    assert blow["outcome"] == "stopped"
    assert 0 <= blow["steps"] < 60
    assert blow["cause"].startswith(f"step {blow['steps'] + 1}: ")
    assert "particle" in blow["cause"] and ("m/s" in blow["cause"] or "n0" in blow["cause"]
                                            or "non-finite" in blow["cause"] or "PPE" in blow["cause"])
    assert refused["outcome"] == "refused" and "Courant" in refused["cause"]
    assert crash["outcome"] == "crashed" and "planted crash" in crash["cause"]
    table = _csv(tmp_path / "stability.csv")
    assert set(report.STABILITY_COLUMNS) <= set(table[0])
    assert [r["outcome"] for r in table] == ["completed", "stopped", "refused", "crashed"]
    doc = json.loads((tmp_path / "stability.json").read_text())
    assert len(doc["rows"]) == 4 and doc["meta"]["columns"]
    assert (tmp_path / "stability.png").stat().st_size > 10_000


@pytest.mark.slow
def test_accuracy_table_columns_failed_run_and_work_precision_png(tmp_path):
    # 0.2 s: by then classic MPS has settled (at 0.1 s its mean bottom pressure is still 25-34 % off)
    ok = report.AccuracyCase("hydrostatic", "bottom pressure error", lambda l0, over: validate.hydrostatic(
        [f"l0={l0}", "run.t_end=0.2", *over]), quick=(0.025, 0.02), full=(0.02,))
    bad = report.AccuracyCase("dambreak_ko", "front", lambda l0, over: validate.dambreak_ko(
        [f"l0={l0}", "run.courant=6", "run.max_courant=10", *over]), quick=(KO_L / 10,), full=(KO_L / 10,),
        variants=("enhanced",))
    rows = report.accuracy(quick=True, cases=[ok, bad], out=tmp_path, peers=tmp_path / "no_peers")
    assert len(rows) == 2 * 2 + 1
    good = [r for r in rows if r["case"] == "hydrostatic"]
    assert {r["variant"] for r in good} == {"standard", "enhanced"}
    for r in good:
        assert r["status"] == "ok" and 0 < r["error"] < 0.3
        assert r["steps"] > 0 and r["n_particles"] > 0
        assert 0 < r["run_s"] <= r["wall_s"] and r["compile_s"] >= 0
    # a finer lattice has more particles
    enh = sorted((r for r in good if r["variant"] == "enhanced"), key=lambda r: -r["l0"])
    assert enh[0]["n_particles"] < enh[1]["n_particles"]
    (failed,) = [r for r in rows if r["case"] == "dambreak_ko"]
    assert failed["status"] == "stopped" and failed["message"].startswith("step ")
    assert math.isnan(failed["error"])
    table = _csv(tmp_path / "accuracy.csv")
    assert list(table[0])[: len(report.ACCURACY_COLUMNS)] == list(report.ACCURACY_COLUMNS)
    assert table[-1]["error"] == ""  # no NaN written
    assert (tmp_path / "accuracy_hydrostatic.png").stat().st_size > 10_000


def test_peer_points_follow_the_peer_files():
    """MPS-Basic at l0 = 0.01: 1326 fluid + 466 wall + 458 dummy particles, RMS 0.0189 vs K&O MPS, and
    ~7.9 ms/step × (T = 3.13 at L = 0.25 m, Δt = 4e-4 s: 884 steps) ≈ 7 s."""
    pts = report.peer_front_points()
    if not pts:
        pytest.skip(f"peer figures missing: none found in {report.peers_dir(None)} (the folder beside the "
                    "reference data, ../shared/peers)")
    mps = {p["label"]: p for p in pts if p["code"] == "MPS-Basic"}
    p = mps["MPS-Basic l0=0.01"]
    assert p["n_particles"] == 1326 + 466 + 458
    assert p["error"] == pytest.approx(0.0189)
    steps = 3.13 / math.sqrt(2 * 9.8 / 0.25) / 4e-4
    assert p["wall_s"] == pytest.approx(steps * 7.9e-3, rel=0.05)
    assert any(q["code"] == "PySPH" for q in pts)
    assert all(np.isfinite(q["wall_s"]) and q["wall_s"] > 0 for q in pts)


def test_report_cases_cover_the_issue_matrix():
    """Three or more resolutions per accuracy case and variant; the stability groups the reports promise."""
    for quick in (True, False):
        for case in report.accuracy_cases(quick):
            assert len(case.quick if quick else case.full) >= 3
            assert {"standard", "enhanced"} <= set(case.variants)
        groups = {c.group for c in report.stability_cases(quick)}
        assert {"density ratio", "impact speed [m/s]", "Courant number", "gas sound speed [m/s]", "resolution",
                "packed closer than l0"} <= groups
    piston = [c for c in report.accuracy_cases(True) if c.name == "piston"][0]
    assert {"enhanced_no_fds", "enhanced_no_gas_ecs"} <= set(piston.variants)


@pytest.fixture(scope="module")
def quick_reports(tmp_path_factory):
    """Both ``--quick`` reports from the command line, run side by side: each is one process of about 10 minutes
    that keeps one core busy, and CI has two. Returns {which: (out_dir, returncode, stdout, stderr)}."""
    runs = {}
    for which in ("stability", "accuracy"):
        out = tmp_path_factory.mktemp(which)
        stdout, stderr = open(out / "stdout.txt", "w"), open(out / "stderr.txt", "w")  # files: no pipe fills up
        proc = subprocess.Popen([sys.executable, "-m", "jcmps.cli", "report", which, "--quick", "--out", str(out)],
                                stdout=stdout, stderr=stderr, text=True)
        runs[which] = (out, proc, stdout, stderr)
    done = {}
    for which, (out, proc, stdout, stderr) in runs.items():
        try:
            code = proc.wait(timeout=1800)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = "timed out after 1800 s"
        stdout.close(), stderr.close()
        done[which] = (out, code, (out / "stdout.txt").read_text(), (out / "stderr.txt").read_text())
    return done


@pytest.mark.slow
@pytest.mark.parametrize("which", ["stability", "accuracy"])
def test_quick_reports_from_the_command_line(quick_reports, which):
    tmp_path, code, stdout, stderr = quick_reports[which]
    assert code == 0, stderr[-2000:]
    summary = json.loads(stdout.strip().splitlines()[-1])
    table = _csv(tmp_path / f"{which}.csv")
    assert summary["rows"] == len(table) > 10
    if which == "stability":
        assert (tmp_path / "stability.png").exists()
        # the piston at the default density ratio and sound speed, and a dam break at Courant 0.1, complete
        done = {(r["group"], r["case"]): r["outcome"] for r in table}
        assert done[("density ratio", "1000")] == "completed"
        assert done[("Courant number", "0.1")] == "completed"
        assert all(r["cause"].startswith("step ") for r in table if r["outcome"] == "stopped")
    else:
        for case in report.accuracy_cases(True):
            assert (tmp_path / f"accuracy_{case.name}.png").exists()
        enhanced = [r for r in table if r["variant"] == "enhanced"]
        assert all(r["status"] == "ok" for r in enhanced)
