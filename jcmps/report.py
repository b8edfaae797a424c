"""Reports: error against run time (work-precision) and numerical stability on stiff and extreme cases.

``jcmps report accuracy [--quick] --out DIR`` runs the validation cases at three or more resolutions for each
scheme variant and writes ``accuracy.csv``, ``accuracy.json`` and one work-precision PNG per case (error against
the run's wall time, log axes). ``jcmps report stability [--quick] --out DIR`` runs a matrix of stiff and extreme
cases for a bounded number of steps and writes ``stability.csv``, ``stability.json`` and ``stability.png`` (a
heat map of the outcomes). The Python API is ``accuracy(quick=..., out=...)`` and ``stability(...)``; both return
the table as a list of dicts.

Scheme variants (``VARIANTS``): ``standard`` is classic MPS (standard source γ(n* − n0)/(n0 Δt), standard
Laplacian, no ECS, no GC); ``enhanced`` is the scene's default HS + HL + ECS + GC; on the liquid–gas piston also
``enhanced_no_fds`` (no density smoothing at the interface) and ``enhanced_no_gas_ecs`` (the gas is compensated
towards n0 like the liquid). The liquid–gas scenes keep their GC-corrected difference gradient in every variant
(the standard gradient's p̂ term breaks the piston, see docs/findings.md).

Time axis: the wall time of the run's time loop without its JIT compile (the first chunk's time less the median
chunk's), since the peer codes are compiled ahead of time; the table also holds the full loop time and the
compile estimate. Peer points (``../shared/peers``) are drawn on the Koshizuka & Oka front diagram; how their
metric and time are matched is in ``peer_front_points``.

Stability outcome: ``completed`` (all steps ran), ``stopped`` (the solver's blow-up check stopped it; the cause is
its message), ``refused`` (a configuration error before the run), ``crashed`` (any other exception). For each
case the table gives the largest pressure of a fluid or wall particle over the good steps against the case's
physical bound, the volume error max_t |⟨n_i/n0⟩ − 1| over interior liquid particles, the largest n_i/n0 and the
CG iteration counts.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import data, eos, validate
from .config import ConfigError
from .scenes.multiphase import gas_eos
from .scenes.tanks import KO_L
from .simulation import Simulation, SimulationError, load_config

# ----------------------------------------------------------------------------------------------------------------
# Variants
# ----------------------------------------------------------------------------------------------------------------

VARIANTS: dict[str, list[str]] = {
    "standard": ["scheme.source=standard", "scheme.laplacian=standard", "scheme.ecs=false", "scheme.gc=false"],
    "enhanced": [],
    "enhanced_no_fds": ["scheme.fds=false"],
    "enhanced_no_gas_ecs": ["scheme.gas_ecs=false"],
}
SINGLE_PHASE_VARIANTS = ("standard", "enhanced")
MULTIPHASE_VARIANTS = ("standard", "enhanced", "enhanced_no_fds", "enhanced_no_gas_ecs")

# ----------------------------------------------------------------------------------------------------------------
# Accuracy (work-precision)
# ----------------------------------------------------------------------------------------------------------------

ACCURACY_COLUMNS = ("case", "variant", "l0", "n_particles", "steps", "wall_s", "compile_s", "run_s", "error",
                    "metric", "status", "message")


@dataclass(frozen=True)
class AccuracyCase:
    """A validation case run at several resolutions: ``run(l0, overrides)`` returns the validation dict, whose
    ``error_key`` entry is the error; ``extra`` keys are copied into the table."""

    name: str
    metric: str
    run: Callable[[float, list[str]], dict[str, Any]]
    quick: tuple[float, ...]
    full: tuple[float, ...]
    variants: tuple[str, ...] = SINGLE_PHASE_VARIANTS
    error_key: str = "value"
    extra: tuple[str, ...] = ()


# The Lobovsky tank is 1.61 m wide; the report uses 1.62 m so that coarser spacings (3, 2, 1.5 cm) divide it.
LOBOVSKY_TANK = 1.62


def _hydrostatic(t_end):
    return lambda l0, over: validate.hydrostatic([f"l0={l0}", f"run.t_end={t_end}", *over])


def _ko(l0, over):
    return validate.dambreak_ko([f"l0={l0}", *over])


def _lobovsky(l0, over):
    # t* = 6 (the metric window's end) is t = 1.05 s at H = 0.3 m
    return validate.dambreak_lobovsky([f"l0={l0}", f"tank_width={LOBOVSKY_TANK}", "run.t_end=1.06", *over])


def _piston(t_end):
    def run(l0, over):
        row, _ = validate.piston_resolution(l0, over, t_end=t_end)
        return {**row, "value": row["rel_error"]}

    return run


def _wedge(l0, over):
    return validate.wedge_run(20.0, l0, over)


def accuracy_cases(quick: bool) -> list[AccuracyCase]:
    """The work-precision cases."""
    return [
        AccuracyCase("hydrostatic", "relative error of the mean bottom pressure vs rho g H",
                     _hydrostatic(0.5 if quick else 1.0), (0.02, 0.0125, 0.01), (0.02, 0.01, 0.005)),
        AccuracyCase("dambreak_ko", "RMS |dZ| of the surge front vs Koshizuka & Oka MPS, T <= 3", _ko,
                     (KO_L / 10, KO_L / 15, KO_L / 20), (KO_L / 10, KO_L / 20, KO_L / 40),
                     extra=("rms_vs_experiment", "t_end_T")),
        AccuracyCase("dambreak_lobovsky",
                     "RMS of sensor-2 p* (3.5 ms moving average) vs the measured median, t* in [2, 6]", _lobovsky,
                     (0.03, 0.02, 0.015), (0.03, 0.02, 0.01), error_key="sensor2_rms_vs_median_filtered",
                     extra=("value",)),
        AccuracyCase("piston", "relative error of the gas-spring period vs 2 pi / omega",
                     _piston(0.08 if quick else 0.12), (0.01, 0.00625, 0.005), (0.01, 0.005, 0.0025),
                     variants=MULTIPHASE_VARIANTS),
        # the 2 l0 face sensors: at l0 = 15 and 10 mm a 10 mm face tap (the validation's C_pmax) holds 0 or 1 particle
        AccuracyCase("wedge_force", "relative error of C_pmax (2 l0 face sensors) vs Zhao & Faltinsen, 20 deg wedge",
                     _wedge, (0.015, 0.01, 0.0075), (0.01, 0.0075, 0.005), error_key="cp_rel_error_2l0_sensors",
                     extra=("position", "force_slope", "cp_rel_error")),
    ]


def _accuracy_row(case: AccuracyCase, variant: str, l0: float, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """One run of ``case`` at ``l0`` with the overrides of ``variant`` and then ``extra``."""
    row: dict[str, Any] = {"case": case.name, "variant": variant, "l0": l0, "metric": case.metric}
    try:
        # short chunks: a run ends at most 20 steps past its t_end, so its wall time covers the metric's span
        res = case.run(l0, VARIANTS[variant] + list(extra) + ["run.output_interval=0", "run.chunk_steps=20"])
    except SimulationError as e:
        r = e.result
        row.update(status="stopped", message=str(e), error=float("nan"), n_particles=None,
                   steps=len(r.records.time) if r is not None and r.records is not None else 0,
                   wall_s=round(r.wall_s, 3) if r else None, compile_s=round(r.compile_s, 3) if r else None)
    else:
        row.update(status="ok", message="", error=float(res[case.error_key]), n_particles=res["n_particles"],
                   steps=res["steps"], wall_s=res["run_wall_s"], compile_s=res["compile_s"])
        for k in case.extra:
            row[k] = res.get(k)
    if row.get("wall_s") is not None:
        row["run_s"] = round(max(row["wall_s"] - (row["compile_s"] or 0.0), 1e-6), 3)
    return row


def accuracy(quick: bool = False, out: str | Path | None = None, cases: list[AccuracyCase] | None = None,
             peers: str | Path | None = None, log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run the work-precision report; write ``accuracy.csv``, ``accuracy.json`` and ``accuracy_<case>.png``."""
    cases = accuracy_cases(quick) if cases is None else cases
    rows = []
    t0 = time.perf_counter()
    for case in cases:
        for variant in case.variants:
            for l0 in (case.quick if quick else case.full):
                row = _accuracy_row(case, variant, l0)
                rows.append(row)
                if log:
                    log(f"{case.name} {variant} l0={l0:.4g}: {row['status']} error={row['error']:.4g} "
                        f"run={row.get('run_s')} s")
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        peer_rows = peer_front_points(peers)
        meta = {"quick": quick, "total_wall_s": round(time.perf_counter() - t0, 1), "columns": ACCURACY_COLUMNS,
                "load_average_1min_at_end": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
                "variants": VARIANTS, "peers": peer_rows}
        _write_table(out / "accuracy", rows, ACCURACY_COLUMNS, meta)
        for case in cases:
            _plot_work_precision(case, [r for r in rows if r["case"] == case.name],
                                 peer_rows if case.name == "dambreak_ko" else [], out / f"accuracy_{case.name}.png")
    return rows


# ----------------------------------------------------------------------------------------------------------------
# Peer points on the Koshizuka & Oka front diagram
# ----------------------------------------------------------------------------------------------------------------


def peers_dir(peers) -> Path:
    if peers is not None:
        return Path(peers)
    return data.data_dir().parent / "peers"


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def peer_front_points(peers: str | Path | None = None, T_span: float = 3.13) -> list[dict[str, Any]]:
    """Peer codes' (wall time, front error) points, matched to jcmps's Koshizuka & Oka metric.

    Error: each peer's RMS ΔZ against the Koshizuka & Oka MPS front at all of its 18 points (T ≤ 2.94), as the
    peers' files give it (``rms_KOMPS`` of MPS-Basic, ``rms_Z_vs_KO_mps`` of PySPH) — jcmps's metric is the same
    RMS at the same points; each code uses its own front (largest x of the fluid) and geometry (MPS-Basic
    L = 0.25 m, PySPH L = 1 m, jcmps L = 0.146 m), which the non-dimensional T and Z absorb.
    Time: wall time per step on 2 threads of clean runs (MPS-Basic: median of its clean runs; PySPH: its quiet
    timings) times the steps the peer needs to cover ``T_span`` in T = t√(2g/L) (jcmps's runs end at
    t = 0.27 s, T = 3.13). Missing files give no points.
    """
    root = peers_dir(peers)
    pts: list[dict[str, Any]] = []
    mps = root / "mps_basic_runs.csv"
    if mps.exists():
        by_l0: dict[float, list[dict[str, str]]] = {}
        for r in _read_csv(mps):
            if r["clean"] == "True" and r["threads"] == "2" and r["rms_KOMPS"]:
                by_l0.setdefault(float(r["l0"]), []).append(r)
        for l0, rs in sorted(by_l0.items(), reverse=True):
            ms = float(np.median([float(r["wall_ms_per_step"]) for r in rs]))
            dt = float(rs[0]["dt"])
            t_span = T_span / math.sqrt(2 * 9.8 / 0.25)
            pts.append({"code": "MPS-Basic", "label": f"MPS-Basic l0={l0:g}", "n_particles": sum(int(rs[0][k]) for k in ("fluid", "wall", "dummy")),
                        "wall_s": ms * 1e-3 * t_span / dt, "error": float(rs[0]["rms_KOMPS"])})
    runs, quiet = root / "pysph_db2d_runs.csv", root / "pysph_db2d_timing_quiet.csv"
    if runs.exists() and quiet.exists():
        run_rows = [r for r in _read_csv(runs) if r["completed"] == "True"]
        for q in _read_csv(quiet):
            if not q.get("ms_per_step_2thr"):
                continue
            m = re.match(r"(\w+) dx ([\d.]+)(?:, CFL ([\d.]+))?", q["case"])
            if not m:
                continue
            scheme, dx, cfl = m.group(1).lower(), float(m.group(2)), m.group(3)
            match = [r for r in run_rows if r["scheme"] == scheme and float(r["dx"]) == dx
                     and (cfl is None or float(r["cfl"]) == float(cfl))]
            if not match or not match[0]["rms_Z_vs_KO_mps"]:
                continue
            r = match[0]
            steps_per_T = float(r["steps"]) / (float(r["tf"]) * math.sqrt(2 * 9.81 / 1.0))
            pts.append({"code": "PySPH", "label": f"PySPH {scheme.upper()} dx={dx:g}" + (f" CFL {cfl}" if cfl else ""),
                        "n_particles": int(r["n_total"]), "wall_s": float(q["ms_per_step_2thr"]) * 1e-3 * steps_per_T
                        * T_span, "error": float(r["rms_Z_vs_KO_mps"])})
    # one point per distinct (label); the "full run" timing line duplicates a case
    seen, unique = set(), []
    for p in pts:
        if p["label"] not in seen:
            seen.add(p["label"])
            unique.append(p)
    return unique


# ----------------------------------------------------------------------------------------------------------------
# Stability matrix
# ----------------------------------------------------------------------------------------------------------------

STABILITY_COLUMNS = ("group", "case", "scene", "outcome", "cause", "steps", "steps_target", "n_particles", "dt",
                     "p_max", "p_bound", "bound", "p_ratio", "volume_error", "n_ratio_max", "cg_iters_mean",
                     "cg_iters_max", "wall_s")


@dataclass(frozen=True)
class StabilityCase:
    """One cell of the stability matrix: a scene with overrides, run for ``steps`` steps; ``bound(sim)`` gives
    (pressure bound [Pa], its name); ``prepare(sim)`` may alter the initial state."""

    group: str
    label: str
    scene: str
    overrides: tuple[str, ...]
    steps: int
    bound: Callable[[Simulation], tuple[float, str]]
    prepare: Callable[[Simulation], None] | None = None


def cushion_bound(sim: Simulation) -> tuple[float, str]:
    """Piston: the pressure at which the gas layer, uniformly compressed, has stored the liquid's kinetic energy
    ½ ρ_l h V², with the solver's own gas EOS (``jcmps.eos.no_escape_bound``: linear or adiabatic). At small V it is
    the small-strain amplitude V c_g √(ρ_g ρ_l h / e0)."""
    p = sim.config.params
    gamma, stiffness = gas_eos(p)
    _, p_max = eos.no_escape_bound(p.rho_liquid * p.liquid_height, p.v0, p.gas_thickness, gamma, stiffness)
    return p_max, "cushion (no escape, own EOS)"


def acoustic_bound(sim: Simulation) -> tuple[float, str]:
    """Liquid impact at the scene's speed scale V = √(2 g H): the water-hammer pressure ρ_l c_l V."""
    ph = sim.setup.phases[0]
    c = ph.cs if math.isfinite(ph.cs) else 1500.0
    return ph.rho * c * sim.setup.u_ref, "rho c V"


def hydrostatic_bound(sim: Simulation) -> tuple[float, str]:
    """A fluid at rest: ρ_l g h (plus the gas column's weight, negligible)."""
    liquid = sim.setup.phases[0]
    p = sim.config.params
    depth = p.liquid_depth if hasattr(p, "liquid_depth") else p.depth
    return liquid.rho * p.gravity * depth, "rho g h"


def _packed(factor: float):
    """Compress the fluid block vertically about the floor: spacing factor · l0 in y (initial strain 1 − factor)."""

    def prepare(sim: Simulation) -> None:
        from .particles import FLUID

        s = sim.state
        fluid = np.asarray(s.kind) == FLUID
        pos = np.asarray(s.pos).copy()
        pos[1, fluid] *= factor
        import jax.numpy as jnp

        sim.state = s._replace(pos=jnp.asarray(pos))

    return prepare


def _packed_bound(factor: float):
    def bound(sim: Simulation) -> tuple[float, str]:
        p = sim.config.params
        return p.rho * p.cs**2 * (1 - factor) + p.rho * p.gravity * p.depth, "rho c^2 strain + rho g H"

    return bound


def stability_cases(quick: bool) -> list[StabilityCase]:
    """The matrix. Quick mode: the piston at l0 = 5 mm (692 particles), the K&O dam break at L/20."""
    n_p = 300 if quick else 800
    piston = ("l0=0.005",)
    out: list[StabilityCase] = []
    for ratio in (1, 10, 100, 1000):
        out.append(StabilityCase("density ratio", f"{ratio}", "piston", piston + (f"rho_gas={1000.0 / ratio:g}",), n_p,
                                 cushion_bound))
    for v in (1, 3, 10, 30):
        out.append(StabilityCase("impact speed [m/s]", f"{v}", "piston", piston + (f"v0={v}", "run.courant=0.1"), n_p,
                                 cushion_bound))
    for v in (1, 3, 10, 30):  # the same impacts with Δt resolving the gas acoustics (acoustic number 0.5)
        out.append(StabilityCase("impact speed, dt = l0/(2 c_g) [m/s]", f"{v}", "piston",
                                 piston + (f"v0={v}", f"run.dt={0.5 * 0.005 / 340}"), 2 * n_p, cushion_bound))
    t_ko = 0.4
    for cfl in ((0.05, 0.1, 0.2, 0.5, 1.0, 2.0) if quick else (0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 4.0)):
        dt = cfl * (KO_L / 20) / math.sqrt(2 * 9.81 * 2 * KO_L)
        out.append(StabilityCase("Courant number", f"{cfl}", "dam_break_ko",
                                 (f"run.courant={cfl}", "run.max_courant=10"), math.ceil(t_ko / dt), acoustic_bound))
    for cs in (50, 150, 340, 1000, 1500):
        out.append(StabilityCase("gas sound speed [m/s]", f"{cs}", "piston", piston + (f"cs_gas={cs}",), n_p,
                                 cushion_bound))
    out += [
        StabilityCase("resolution", "K&O L/10", "dam_break_ko", (f"l0={KO_L / 10}",),
                      math.ceil(t_ko / (0.1 * KO_L / 10 / math.sqrt(2 * 9.81 * 2 * KO_L))), acoustic_bound),
        StabilityCase("resolution", "K&O L/40", "dam_break_ko", (f"l0={KO_L / 40}",), 400 if quick else 2000,
                      acoustic_bound),
        StabilityCase("resolution", "piston e0/l0=5", "piston", ("l0=0.01",), n_p, cushion_bound),
        StabilityCase("resolution", "piston e0/l0=40", "piston", ("l0=0.00125",), 200 if quick else n_p,
                      cushion_bound),
    ]
    for f in (0.9, 0.75, 0.5):
        out.append(StabilityCase("packed closer than l0", f"{f} l0", "hydrostatic", (), 300 if quick else 1000,
                                 _packed_bound(f), _packed(f)))
    out += [
        StabilityCase("liquid-gas tanks", "two_layer", "two_layer", (), 500 if quick else 1500, hydrostatic_bound),
        StabilityCase("liquid-gas tanks", "dam_break_air l0=2cm, tank 1.62 m", "dam_break_air", ("l0=0.02", "tank_width=1.62"),
                      400 if quick else 1500, acoustic_bound),
    ]
    return out


def _stability_row(case: StabilityCase) -> dict[str, Any]:
    chunk = min(100, case.steps)
    target = math.ceil(case.steps / chunk) * chunk  # whole chunks, as the committed report was measured
    row: dict[str, Any] = {"group": case.group, "case": case.label, "scene": case.scene, "steps_target": target,
                           "overrides": " ".join(case.overrides)}
    t0 = time.perf_counter()
    res = None
    try:
        sim = Simulation(load_config(case.scene, ["run.progress=false", "run.output_interval=0",
                                                  f"run.chunk_steps={chunk}", *case.overrides]))
        if case.prepare:
            case.prepare(sim)
        row["n_particles"], row["dt"] = sim.n_particles, sim.dt
        row["p_bound"], row["bound"] = case.bound(sim)
        try:
            res = sim.run(t_end=target * sim.dt * (1 - 1e-9))
            row.update(outcome="completed", cause="")
        except SimulationError as e:
            res = e.result
            row.update(outcome="stopped", cause=str(e))
    except ConfigError as e:
        row.update(outcome="refused", cause=str(e))
    except Exception as e:  # noqa: BLE001  (a crash is a finding of the report, recorded with its traceback tail)
        row.update(outcome="crashed", cause=f"{type(e).__name__}: {e} | "
                   + traceback.format_exc(limit=2).strip().splitlines()[-1])
    row["wall_s"] = round(time.perf_counter() - t0, 2)
    r = res.records if res is not None else None
    if r is not None and len(r.time):
        row["steps"] = int(len(r.time))
        row["p_max"] = float(np.max(r.p_max))
        row["p_ratio"] = row["p_max"] / row["p_bound"] if row.get("p_bound") else None
        row["volume_error"] = float(np.max(np.abs(r.mean_n_ratio - 1)))
        row["n_ratio_max"] = float(np.max(r.n_ratio_max))
        row["cg_iters_mean"] = float(np.mean(r.cg_iters))
        row["cg_iters_max"] = int(np.max(r.cg_iters))
    else:
        row["steps"] = 0
    return row


def stability(quick: bool = False, out: str | Path | None = None, cases: list[StabilityCase] | None = None,
              log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run the stability matrix; write ``stability.csv``, ``stability.json`` and ``stability.png``."""
    cases = stability_cases(quick) if cases is None else cases
    rows = []
    t0 = time.perf_counter()
    for case in cases:
        row = _stability_row(case)
        rows.append(row)
        if log:
            log(f"{case.group} {case.label}: {row['outcome']} after {row['steps']}/{row['steps_target']} steps "
                f"({row['wall_s']} s) {row['cause'][:160]}")
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        meta = {"quick": quick, "total_wall_s": round(time.perf_counter() - t0, 1), "columns": STABILITY_COLUMNS,
                "load_average_1min_at_end": round(os.getloadavg()[0], 2), "cpus": os.cpu_count()}
        _write_table(out / "stability", rows, STABILITY_COLUMNS + ("overrides",), meta)
        _plot_stability(rows, out / "stability.png")
    return rows


# ----------------------------------------------------------------------------------------------------------------
# Output
# ----------------------------------------------------------------------------------------------------------------


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating, np.integer)):
        return _clean(v.item())
    return v


def _write_table(stem: Path, rows: list[dict[str, Any]], columns: tuple[str, ...], meta: dict[str, Any]) -> None:
    """``stem.csv`` (the named columns first, then any extra keys) and ``stem.json`` ({meta, rows})."""
    extra = sorted({k for r in rows for k in r} - set(columns))
    cols = list(columns) + extra
    with open(stem.with_suffix(".csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if _clean(r.get(k)) is None else _clean(r.get(k))) for k in cols})
    with open(stem.with_suffix(".json"), "w") as f:
        json.dump({"meta": meta, "rows": [{k: _clean(v) for k, v in r.items()} for r in rows]}, f, indent=1)


def _plot_work_precision(case: AccuracyCase, rows, peer_rows, path: Path) -> None:
    from . import plotting  # noqa: F401  (selects the Agg backend)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5))
    for k, variant in enumerate(case.variants):
        rs = [r for r in rows if r["variant"] == variant]
        ok = [r for r in rs if r["status"] == "ok" and r["error"] > 0]
        if ok:
            ax.plot([r["run_s"] for r in ok], [r["error"] for r in ok], "o-", color=f"C{k}", label=f"jcmps {variant}")
            for r in ok:
                ax.annotate(f"{r['n_particles']}", (r["run_s"], r["error"]), fontsize=6, xytext=(3, 3),
                            textcoords="offset points", color=f"C{k}")
        failed = [r for r in rs if r["status"] != "ok"]
        if failed:
            ax.plot([], [], "x", color=f"C{k}", label=f"jcmps {variant}: {len(failed)} run(s) stopped (blow-up)")
    markers = {"MPS-Basic": "s", "PySPH": "^"}
    for code in sorted({p["code"] for p in peer_rows}):
        ps = [p for p in peer_rows if p["code"] == code]
        ax.plot([p["wall_s"] for p in ps], [p["error"] for p in ps], markers.get(code, "D"), mfc="none", color="k",
                label=f"{code} (peer, 2 threads)")
        for p in ps:
            ax.annotate(p["label"].replace(code + " ", ""), (p["wall_s"], p["error"]), fontsize=6, xytext=(3, -8),
                        textcoords="offset points")
    if any(r["status"] == "ok" and r["error"] > 0 for r in rows) or peer_rows:
        ax.set_xscale("log")
        ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "no run completed", transform=ax.transAxes, ha="center")
    ax.set_xlabel("wall time of the run [s] (jcmps: time loop without JIT compile)")
    ax.set_ylabel("error")
    ax.set_title(f"{case.name}: {case.metric}", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


_OUTCOME_COLOUR = {"completed": 0, "stopped": 1, "refused": 2, "crashed": 3}


def _short_cause(cause: str) -> str:
    if not cause:
        return ""
    for needle, short in (("non-finite", "NaN"), ("moves at", "speed"), ("number density", "n/n0"),
                          ("PPE did not converge", "PPE"), ("Courant", "refused dt")):
        if needle in cause:
            return short
    return cause.split(":")[0][:12]


def _plot_stability(rows, path: Path) -> None:
    from . import plotting  # noqa: F401
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    groups = list(dict.fromkeys(r["group"] for r in rows))
    width = max(sum(r["group"] == g for r in rows) for g in groups)
    grid = np.full((len(groups), width), np.nan)
    fig, ax = plt.subplots(figsize=(1.55 * width + 2.5, 0.75 * len(groups) + 1.5))
    cmap = ListedColormap(["#8fd18f", "#f2c14e", "#b0b0b0", "#e06666"])
    for i, g in enumerate(groups):
        for j, r in enumerate([r for r in rows if r["group"] == g]):
            grid[i, j] = _OUTCOME_COLOUR[r["outcome"]]
            ratio = r.get("p_ratio")
            lines = [r["case"], f"{r['steps']}/{r['steps_target']} steps"]
            if ratio is not None:
                lines.append(f"p/bound {ratio:.2g}")
            if r["outcome"] != "completed":
                lines.append(_short_cause(r["cause"]))
            ax.text(j, i, "\n".join(lines), ha="center", va="center", fontsize=6.5)
    ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=-0.5, vmax=3.5, aspect="auto")
    ax.set_yticks(range(len(groups)), groups, fontsize=8)
    ax.set_xticks([])
    ax.set_title("Stability matrix: green completed, amber stopped by the blow-up check (cause), "
                 "grey refused, red crashed", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


__all__ = ["VARIANTS", "AccuracyCase", "StabilityCase", "accuracy", "accuracy_cases", "peer_front_points",
           "stability", "stability_cases"]
