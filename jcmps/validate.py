"""Named validation cases: each runs a scene and returns its metric, tolerance and pass/fail.

``jcmps validate CASE [--json]`` prints one JSON object with ``case``, ``metric``, ``value``, ``tolerance``,
``passed``, ``wall_s``, ``n_particles`` and case-specific details. Cases that need reference data raise
``jcmps.data.DataMissing`` naming the missing file.

* ``hydrostatic``: bottom pressure of a tank at rest, time-averaged over the second half of the run, against
  ρ g H; drift between the third and fourth quarters; fluctuation (standard deviation) reported.
* ``dambreak_ko``: surge front Z = x/L against Koshizuka & Oka's (1996) own MPS result, RMS |ΔZ| for T ≤ 3
  (T = t √(2g/L)); the RMS against their experiment is reported beside it, not tuned to.
* ``piston``: a liquid column on a gas layer in a closed channel; period of the gas pressure against
  2π/ω, ω² = ρ_g Cs_g²/(ρ_l h e0), at l0 = 5, 2.5, 1.25 mm (e0/l0 = 10, 20, 40).
* ``gas_column``: the same channel, the liquid striking at V = 1 m/s with Δt resolving the gas acoustics; the
  pressure behind the acoustic front at mid-height against ρ_g Cs_g V.
* ``dambreak_lobovsky``: far-wall sensors 1 and 2 against the measured run of Lobovsky et al. (2014): peak p*
  and its time t* (raw probe signal), and the fraction of the sensor-2 history inside the measured 2.5–97.5 %
  band, t* ∈ [2, 6], both for the raw signal and for a centred moving average over Δt* = 0.02 (3.5 ms at
  H = 0.3 m; the metric uses the averaged signal, the raw fraction is reported beside it).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import data, plotting
from .config import ConfigError
from .simulation import Simulation, load_config


def _sim(scene: str, defaults: list[str], overrides: list[str] | None) -> Simulation:
    return Simulation(load_config(scene, defaults + list(overrides or [])))


def _timing(res) -> dict[str, float]:
    """Wall time of a run's time loop and the JIT compile time inside it (first chunk less a typical chunk)."""
    return {"run_wall_s": round(res.wall_s, 3), "compile_s": round(res.compile_s, 3)}


def hydrostatic(overrides=None, out_dir: Path | None = None, tolerance: float = 0.02) -> dict[str, Any]:
    sim = _sim("hydrostatic", ["run.t_end=1.0", "run.progress=false"], overrides)
    res = sim.run()
    t, p = res.probe("bottom")
    rho, g, depth = sim.config.params.rho, sim.config.params.gravity, sim.config.params.depth
    ref = rho * g * depth
    n = len(t)
    half = p[n // 2 :]
    q3, q4 = p[n // 2 : 3 * n // 4], p[3 * n // 4 :]
    mean = float(np.mean(half))
    err = abs(mean - ref) / ref
    drift = abs(float(np.mean(q4) - np.mean(q3))) / ref
    fluct = float(np.std(half)) / ref
    if out_dir:
        plotting.comparison(
            [(t, p / ref, "jcmps bottom probe", "line"), (t, np.ones_like(t), "rho g H", "line")],
            Path(out_dir) / "hydrostatic.png", "t [s]", "p / (rho g H)", "Hydrostatic tank: bottom pressure",
        )
    n_fluid = res.records.n_fluid
    return {
        "metric": "relative error of the time-averaged bottom pressure vs rho g H",
        "value": err,
        "tolerance": tolerance,
        "passed": bool(err <= tolerance and drift <= 0.01 and n_fluid[-1] == n_fluid[0]),
        "mean_pa": mean,
        "reference_pa": ref,
        "drift": drift,
        "fluctuation": fluct,
        "mean_n_ratio_final": float(res.records.mean_n_ratio[-1]),
        "fluid_particles_lost": int(n_fluid[0] - n_fluid[-1]),
        "hl_normalisation": sim.config.scheme.hl_normalisation,
        "l0": sim.setup.l0,
        "steps": len(t),
        "cg_iters_mean": float(np.mean(res.records.cg_iters)),
        "n_particles": sim.n_particles,
        **_timing(res),
    }


def _rms_front(T, Z, ref, t_max=3.0):
    m = ref[:, 0] <= t_max
    zi = np.interp(ref[m, 0], T, Z)
    return float(np.sqrt(np.mean((zi - ref[m, 1]) ** 2)))


def dambreak_ko(overrides=None, out_dir: Path | None = None, tolerance: float = 0.05) -> dict[str, Any]:
    mps = data.ko_front_mps()
    exp = data.ko_front_experiment()
    sim = _sim("dam_break_ko", ["run.t_end=0.27", "run.progress=false"], overrides)
    res = sim.run()
    L = sim.config.params.column_width
    g = sim.config.params.gravity
    T = res.records.time * math.sqrt(2 * g / L)
    Z = res.records.front / L
    rms_mps = _rms_front(T, Z, mps)
    rms_exp = _rms_front(T, Z, exp)
    if out_dir:
        plotting.comparison(
            [(T, Z, f"jcmps (l0 = L/{round(L / sim.setup.l0)})", "line"),
             (mps[:, 0], mps[:, 1], "Koshizuka & Oka 1996, MPS", "points"),
             (exp[:, 0], exp[:, 1], "Koshizuka & Oka 1996, experiment", "points")],
            Path(out_dir) / "dambreak_ko_front.png", "T = t sqrt(2g/L)", "Z = x/L", "Dam break: surge front",
        )
    return {
        "metric": "RMS |dZ| vs Koshizuka & Oka MPS, T <= 3",
        "value": rms_mps,
        "tolerance": tolerance,
        "passed": bool(rms_mps <= tolerance),
        "rms_vs_experiment": rms_exp,
        "l0": sim.setup.l0,
        "L_over_l0": L / sim.setup.l0,
        "steps": len(T),
        "cg_iters_mean": float(np.mean(res.records.cg_iters)),
        "mean_n_ratio_max": float(np.max(res.records.mean_n_ratio)),
        "n_particles": sim.n_particles,
        "t_end_T": float(T[-1]),
        **_timing(res),
    }


def moving_average(t, x, window):
    """Centred boxcar average of x(t) over a time window (uniform steps assumed)."""
    dt = float(np.mean(np.diff(t))) if len(t) > 1 else 1.0
    k = max(1, int(round(window / dt)))
    if k <= 1:
        return np.asarray(x, float)
    kernel = np.ones(k) / k
    padded = np.pad(np.asarray(x, float), (k // 2, k - 1 - k // 2), mode="edge")
    return np.convolve(padded, kernel, mode="valid")


LOBOVSKY_WINDOW_T_STAR = 0.02


def dambreak_lobovsky(overrides=None, out_dir: Path | None = None, tolerance: float = 0.5) -> dict[str, Any]:
    meas1 = data.lobovsky_pressure("sensor1")
    meas2 = data.lobovsky_pressure("sensor2")
    band = data.lobovsky_sensor2_band()
    sim = _sim("dam_break", ["run.t_end=1.25", "run.progress=false"], overrides)
    res = sim.run()
    prm = sim.config.params
    H, g, rho = prm.column_height, prm.gravity, prm.rho
    t_star = res.records.time * math.sqrt(g / H)
    out: dict[str, Any] = {}
    curves = []
    for name, meas in (("sensor1", meas1), ("sensor2", meas2)):
        if name not in res.probe_names:
            raise ConfigError(f"dambreak_lobovsky needs probe {name}; the scene defines {res.probe_names}")
        _, p = res.probe(name)
        ps = p / (rho * g * H)
        k = int(np.argmax(ps))
        km = int(np.argmax(meas[:, 1]))
        out[name] = {"peak_p_star": float(ps[k]), "peak_t_star": float(t_star[k]),
                     "measured_peak_p_star": float(meas[km, 1]), "measured_peak_t_star": float(meas[km, 0])}
        curves.append((t_star, ps, f"jcmps {name}", "line"))
        curves.append((meas[:, 0], meas[:, 1], f"Lobovsky 2014 {name}", "line"))
    _, p2 = res.probe("sensor2")
    p2s = p2 / (rho * g * H)
    p2f = moving_average(t_star, p2s, LOBOVSKY_WINDOW_T_STAR)
    win = (band[:, 0] >= 2.0) & (band[:, 0] <= 6.0)

    def in_band(series):
        v = np.interp(band[win, 0], t_star, series)
        return float(np.mean((v >= band[win, 1]) & (v <= band[win, 3])))

    frac, frac_raw = in_band(p2f), in_band(p2s)
    curves.append((t_star, p2f, f"jcmps sensor2, moving average dt* = {LOBOVSKY_WINDOW_T_STAR}", "line"))
    if out_dir:
        plotting.comparison(curves, Path(out_dir) / "dambreak_lobovsky_pressure.png", "t* = t sqrt(g/H)",
                            "p* = p/(rho g H)", "Dam break: far-wall pressure vs Lobovsky et al. 2014",
                            band=(band[:, 0], band[:, 1], band[:, 3], "sensor 2, 2.5-97.5 % band"))
    out.update({
        "metric": "fraction of the sensor-2 history (moving average) inside the measured 2.5-97.5 % band, t* in [2, 6]",
        "value": frac,
        "band_fraction_raw": frac_raw,
        "sensor2_rms_vs_median_filtered": float(np.sqrt(np.mean(
            (np.interp(band[win, 0], t_star, p2f) - band[win, 2]) ** 2))),
        "tolerance": tolerance,
        "passed": bool(frac >= tolerance),
        "l0": sim.setup.l0,
        "steps": len(t_star),
        "cg_iters_mean": float(np.mean(res.records.cg_iters)),
        "n_particles": sim.n_particles,
        **_timing(res),
    })
    return out


def oscillation_period(t, x) -> float:
    """Mean period of x(t) from its upward crossings of its mean, each located by linear interpolation."""
    y = np.asarray(x) - np.mean(x)
    k = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    if len(k) < 2:
        return float("nan")
    tc = t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k])
    return float(np.mean(np.diff(tc)))


PISTON_RESOLUTIONS = (0.005, 0.0025, 0.00125)


def piston_resolution(l0: float, overrides=None, t_end: float = 0.12) -> tuple[dict[str, Any], tuple]:
    """One piston run at spacing ``l0``: its period error and timing, and the (time, gas pressure) history."""
    sim = _sim("piston", [f"l0={l0}", "v0=0.005", f"run.t_end={t_end}", "run.progress=false"], overrides)
    res = sim.run()
    t, p = res.probe("gas")
    T = oscillation_period(t, p)
    T_ref = sim.setup.scales["period"]
    _, area_gas = res.phase_area("gas")
    row = {"l0": sim.setup.l0, "e0_over_l0": sim.config.params.gas_thickness / sim.setup.l0, "period_s": T,
           "period_ref_s": T_ref, "rel_error": abs(T / T_ref - 1),
           "gas_area_change": float(np.max(np.abs(area_gas / area_gas[0] - 1))),
           "max_speed": float(np.max(res.records.max_speed)), "wall_s": round(res.wall_s, 2),
           "steps": len(t), "n_particles": sim.n_particles, **_timing(res)}
    return row, (t, p)


def piston(overrides=None, out_dir: Path | None = None, tolerance: float = 0.03) -> dict[str, Any]:
    """Liquid piston on a gas layer: oscillation period of the gas pressure vs 2π/ω at three resolutions."""
    rows, curves = [], []
    n_particles = 0
    for l0 in PISTON_RESOLUTIONS:
        row, (t, p) = piston_resolution(l0, overrides)
        rows.append(row)
        curves.append((t / row["period_ref_s"], p, f"l0 = {l0:g} m", "line"))
        n_particles = row["n_particles"]
    errors = [r["rel_error"] for r in rows]
    if out_dir:
        plotting.comparison(curves, Path(out_dir) / "piston.png", "t / T_theory", "gas pressure [Pa]",
                            "Liquid piston on a gas layer: gas pressure")
    return {
        "metric": "relative error of the oscillation period vs 2 pi / omega, finest resolution",
        "value": errors[-1],
        "tolerance": tolerance,
        "passed": bool(errors[-1] <= tolerance and errors[-1] < errors[0]),
        "resolutions": rows,
        "n_particles": n_particles,
    }


def gas_column(overrides=None, out_dir: Path | None = None, tolerance: float = 0.10) -> dict[str, Any]:
    """A gas layer struck by a liquid column at speed V: the pressure behind the acoustic front vs ρ_g Cs_g V."""
    sim = _sim("piston", ["v0=1.0", "run.dt=2e-6", "run.t_end=3e-4", "run.output_interval=0", "run.progress=false"],
               overrides)
    res = sim.run()
    prm = sim.config.params
    t, p = res.probe("gas_mid")
    transit = prm.gas_thickness / prm.cs_gas
    # the front passes the mid-height probe at 0.5 transit; the reflection from the bottom returns at 1.5
    window = (t >= 0.65 * transit) & (t <= 1.25 * transit)
    jump = float(np.median(p[window]))
    ref = sim.setup.scales["jump"]
    err = abs(jump / ref - 1)
    if out_dir:
        _, pb = res.probe("bottom")
        plotting.comparison(
            [(t / transit, p / ref, "gas, mid-height", "line"), (t / transit, pb / ref, "gas, bottom wall", "line")],
            Path(out_dir) / "gas_column.png", "t Cs_g / e0", "p / (rho_g Cs_g V)",
            "Gas column struck at speed V",
        )
    return {
        "metric": "relative error of the pressure jump behind the acoustic front vs rho_g Cs_g V",
        "value": err,
        "tolerance": tolerance,
        "passed": bool(err <= tolerance),
        "jump_pa": jump,
        "reference_pa": ref,
        "acoustic_number": sim.limits()["acoustic"],
        "n_particles": sim.n_particles,
    }


CASES: dict[str, Callable[..., dict[str, Any]]] = {
    "hydrostatic": hydrostatic,
    "dambreak_ko": dambreak_ko,
    "dambreak_lobovsky": dambreak_lobovsky,
    "piston": piston,
    "gas_column": gas_column,
}


def run_case(name: str, overrides=None, out_dir: str | Path | None = None) -> dict[str, Any]:
    """Run validation case ``name`` and return its JSON-ready result."""
    if name not in CASES:
        raise ConfigError(f"unknown validation case {name!r}; cases: {', '.join(CASES)}")
    if out_dir:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = CASES[name](overrides=overrides, out_dir=Path(out_dir) if out_dir else None)
    wall = time.perf_counter() - t0
    return {"case": name, "metric": res.pop("metric"), "value": res.pop("value"), "tolerance": res.pop("tolerance"),
            "passed": res.pop("passed"), "wall_s": round(wall, 2), "n_particles": res.pop("n_particles"), **res}
