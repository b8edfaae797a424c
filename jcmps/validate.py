"""Named validation cases: each runs a scene and returns its metric, tolerance and pass/fail.

``jcmps validate CASE [--json]`` prints one JSON object with ``case``, ``metric``, ``value``, ``tolerance``,
``passed``, ``wall_s``, ``n_particles`` and case-specific details. Cases that need reference data raise
``jcmps.data.DataMissing`` naming the missing file.

* ``hydrostatic``: bottom pressure of a tank at rest, time-averaged over the second half of the run, against
  ρ g H; drift between the third and fourth quarters; fluctuation (standard deviation) reported.
* ``dambreak_ko``: surge front Z = x/L against Koshizuka & Oka's (1996) own MPS result, RMS |ΔZ| for T ≤ 3
  (T = t √(2g/L)); the RMS against their experiment is reported beside it, not tuned to.
* ``piston``: a liquid column on a gas layer in a closed channel; period of the gas pressure against
  2π/ω, ω² = ρ_g Cs_g²/(ρ_l h e0), at l0 = 5, 2.5, 1.25 mm (e0/l0 = 10, 20, 40; ``--resolutions`` replaces the
  series).
* ``gas_column``: the same channel, the liquid striking at V = 1 m/s with Δt resolving the gas acoustics; the
  pressure behind the acoustic front at mid-height against ρ_g Cs_g V.
* ``two_layer``: gas over liquid in a closed tank at rest (no Dirichlet row), 1 s: the bottom pressure,
  time-averaged over the second half, against ρ_l g h_l + ρ_g g h_g plus the gas pressure level (the lid probe,
  averaged over the same time); the continuity of the pressure across the interface (the final particles within
  2 l0 below and above y = h_l, each brought to y = h_l along its own phase's hydrostatic gradient, their mean
  difference over ρ_l g h_l); the drift of the gas level, the phases' area changes and the largest speed.
* ``liquid_impact``: a liquid body with a curved front (compressible liquid, c_l resolved by Δt) hits a wall in
  void and through gas: the no-gas peak wall pressure against the acoustic value ρ_l c_l V, the peak with gas
  against the peak without, the gas-pocket pressure (its volume-weighted mean) against its equation of state at
  the pocket's measured area (at the pocket's pressure peak), and the largest change of each phase's area.
* ``wedge_wagner``: a wedge entering still water at constant V (gravity off, c_l = 50 m/s, i.e. Mach 0.02), deadrise
  20° and 30°, l0 = 5, 2.5, 1.25 mm (``--resolutions`` replaces the series), up to 0.8 of the time the Wagner
  contact point needs to reach the chines: the force rate k = (dF/dt)/(ρ V³) (a straight-line fit over the last
  three quarters of the run; the through-origin fit F = k t is reported beside it) against von Kármán's π cot²β and
  Wagner's (π³/4) cot²β, reported as its position between them (0 = von Kármán, 1 = Wagner);
  and C_pmax from three face taps at 0.25, 0.5 and 0.75 b (``jcmps.probes``: 10 mm transducers, the force on the
  wall particles within 5 mm of the tap centre over their length, the same footprint at every l0): each tap's peak
  of its signal averaged over the time Wagner's contact point takes to cross the tap (10 mm / ċ), the mean over the
  taps, against Zhao & Faltinsen (17.8 at 20°, 6.93 at 30°). The metric is the C_pmax error at the finest
  resolution, worst of the two angles. Beside it: the raw tap peaks; the earlier sensors (fluid and wall particles
  within 2 l0, averaged over 2 l0 / ċ: a footprint that shrinks with l0), their C_pmax and error; and the median
  over the run's last three quarters of the largest wall-particle pressure on the wedge at each step
  (``cp_face_peak_median``: the load of the wetting-front particle, the spike that a shrinking footprint follows);
  and what the same taps, read the same way, give in Wagner's composite solution (``cp_taps_wagner_composite``,
  ``jcmps.scenes.slamming.wagner_tap_cp``; their peak is below (π²/4) cot²β where the peak is narrower than a
  tap) with the ratio of the measured tap mean to it (``cp_taps_over_wagner_composite``). The run carries 13 taps,
  every 0.05 b from 0.20 to 0.80 b; the ten up to 0.65 b are also read as a similarity profile
  (``similarity_profile``: each averaged tap signal at ξ = x/(ċ t), ξ ≥ 0.82, averaged over the taps), reported as
  ``cp_profile_max`` at ``cp_profile_xi``, the taps' relative spread there (``cp_profile_tap_spread``: how well
  they collapse onto one profile) and the composite read the same way (``cp_profile_composite_max``); the mean of
  the same ten taps' time maxima (``cp_max_profile_taps``, the validation's reading over ten taps rather than
  three) and every tap's time maximum (``cp_taps_all``) are beside it; with
  ``--out``, ``wedge_profile_<β>deg.png`` draws it at the finest l0.
* ``plate_cushion``: a plate falling onto water with and without air (``plate_drop``): peak plate pressure with
  air against without and against ρ_l c_l V, the peak against impact speed at three speeds with its fitted
  exponent, the cushion pressure (the mean pressure of the gas under the plate, region ``cushion``; the plate's
  own peak includes the water's impact once the air has escaped) against the no-escape energy bound, and the
  plate's momentum balance.
* ``dambreak_lobovsky``: far-wall sensors 1 and 2 against the measured run of Lobovsky et al. (2014): peak p*
  and its time t* (raw probe signal), and the fraction of the sensor-2 history inside the measured 2.5–97.5 %
  band, t* ∈ [2, 6], both for the raw signal and for a centred moving average over Δt* = 0.02 (3.5 ms at
  H = 0.3 m; the metric uses the averaged signal, the raw fraction is reported beside it).

``jcmps validate all --json --out DIR`` runs every case in ``CASES`` (``run_all``): each finished case is written to
``DIR/<case>.json`` at once, a case whose file is there is not run again (an interrupted run resumes where it
stopped; ``--force`` reruns), and ``DIR/results.json`` (``rows``) and ``DIR/results.md`` (one table) close it.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import data, eos, plotting
from .scenes.multiphase import gas_eos, gas_sound_speed
from .signals import moving_average
from .config import ConfigError
from .simulation import Simulation, SimulationError, load_config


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
    prm = sim.config.params
    # the pressure amplitude against rho_l h omega v0 (the liquid column's momentum against the gas spring)
    amplitude = 0.5 * float(np.max(p) - np.min(p)) / (prm.rho_liquid * prm.liquid_height * sim.setup.scales["omega"]
                                                      * prm.v0)
    row = {"l0": sim.setup.l0, "e0_over_l0": prm.gas_thickness / sim.setup.l0, "period_s": T,
           "period_ref_s": T_ref, "rel_error": abs(T / T_ref - 1), "amplitude_ratio": amplitude,
           "converged": bool(np.all(res.records.converged)),
           "gas_area_change": float(np.max(np.abs(area_gas / area_gas[0] - 1))),
           "max_speed": float(np.max(res.records.max_speed)), "wall_s": round(res.wall_s, 2),
           "steps": len(t), "n_particles": sim.n_particles, **_timing(res)}
    return row, (t, p)


def piston(overrides=None, out_dir: Path | None = None, tolerance: float = 0.03,
           resolutions=PISTON_RESOLUTIONS) -> dict[str, Any]:
    """Liquid piston on a gas layer: oscillation period of the gas pressure vs 2π/ω at three resolutions."""
    rows, curves = [], []
    n_particles = 0
    for l0 in resolutions:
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
    transit = prm.gas_thickness / gas_sound_speed(prm)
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


def two_layer(overrides=None, out_dir: Path | None = None, tolerance: float = 0.02) -> dict[str, Any]:
    """Closed two-layer tank at rest: bottom pressure, interface continuity and the gas pressure level."""
    sim = _sim("two_layer", ["run.t_end=1.0", "run.progress=false"], overrides)
    res, stop = _run_to_stop(sim)
    prm = sim.config.params
    g, h_l, h_g = prm.gravity, prm.liquid_depth, prm.tank_height - prm.liquid_depth
    column = prm.rho_liquid * g * h_l + prm.rho_gas * g * h_g
    t, bottom = res.probe("bottom")
    _, top = res.probe("top")
    n = len(t)
    half = slice(n // 2, None)
    level = float(np.mean(top[half])) if n else float("nan")
    mean_bottom = float(np.mean(bottom[half])) if n else float("nan")
    err = abs(mean_bottom - level - column) / column
    # continuity across the interface at the end of the run
    st = res.state
    pos, p, kind, phase = (np.asarray(a) for a in (st.pos, st.p, st.kind, st.phase))
    y, l0 = pos[1], sim.setup.l0
    liq = (kind == 0) & (phase == 0) & (y > h_l - 2 * l0) & (y <= h_l)
    gas = (kind == 0) & (phase == 1) & (y >= h_l) & (y < h_l + 2 * l0)
    p_liq = float(np.mean(p[liq] - prm.rho_liquid * g * (h_l - y[liq]))) if liq.any() else float("nan")
    p_gas = float(np.mean(p[gas] + prm.rho_gas * g * (y[gas] - h_l))) if gas.any() else float("nan")
    jump = abs(p_liq - p_gas) / (prm.rho_liquid * g * h_l)
    _, area_l = res.phase_area("liquid")
    _, area_g = res.phase_area("gas")
    q = n // 4
    drift = abs(float(np.mean(top[3 * q:]) - np.mean(top[2 * q:3 * q]))) / column if n >= 4 else float("nan")
    if out_dir and n:
        plotting.comparison(
            [(t, (bottom - top) / column, "(bottom - lid) probe", "line"),
             (t, top / column, "lid probe (gas level)", "line"),
             (t, np.ones_like(t), "rho_l g h_l + rho_g g h_g", "line")],
            Path(out_dir) / "two_layer.png", "t [s]", "p / (rho_l g h_l + rho_g g h_g)",
            "Closed two-layer tank: bottom pressure above the gas level",
        )
    return {
        "metric": "relative error of the time-averaged bottom pressure vs rho_l g h_l + rho_g g h_g + gas level",
        "value": err,
        "tolerance": tolerance,
        "passed": bool(stop is None and err <= tolerance and jump <= tolerance),
        "stopped": stop,
        "steps": n,
        "t_end_s": float(t[-1]) if n else 0.0,
        "bottom_mean_pa": mean_bottom,
        "gas_level_pa": level,
        "column_pa": column,
        "gas_level_drift": drift,
        "interface_jump": jump,
        "interface_liquid_pa": p_liq,
        "interface_gas_pa": p_gas,
        "area_change": {"liquid": float(np.max(np.abs(area_l / area_l[0] - 1))),
                        "gas": float(np.max(np.abs(area_g / area_g[0] - 1)))},
        "max_speed": float(np.max(res.records.max_speed)),
        "n_ratio_max": float(np.max(res.records.n_ratio_max)),
        "l0": sim.setup.l0,
        "n_particles": sim.n_particles,
        **_timing(res),
    }


def _run_to_stop(sim: Simulation) -> tuple[Any, str | None]:
    """(result, None) of a completed run, or (the records up to the last good step, the stop message)."""
    try:
        return sim.run(), None
    except SimulationError as err:
        if err.result is None:
            raise
        return err.result, str(err)


def impact_run(gas: bool, overrides) -> tuple[Simulation, Any, str | None]:
    """One liquid_impact run; a numerical stop is kept as its message and the records up to the last good step."""
    sim = _sim("liquid_impact", [f"gas={str(gas).lower()}", "run.progress=false"], overrides)
    return (sim, *_run_to_stop(sim))


def _largest(series) -> float:
    """The largest value of a per-step record (nan for a run without records)."""
    return float(np.max(series)) if len(series) else float("nan")


def _area_change(res, names) -> dict[str, float]:
    out = {}
    for name in names:
        _, a = res.phase_area(name)
        out[name] = float(np.max(np.abs(a / a[0] - 1))) if len(a) else float("nan")
    return out


def pocket_eos(res, prm) -> dict[str, Any]:
    """The pocket's pressure at its peak against the gas's own EOS (``jcmps.scenes.multiphase.gas_eos``) at the
    pocket's measured area, p_EOS = ρ_g c_g² (x − 1) (linear) or p_atm (x^γ − 1) (adiabatic), x = N l0²/A (N gas
    particles in the pocket region, A their summed area).

    The pocket's pressure is its volume-weighted mean p̄_V = Σ p_i A_i / A (``jcmps.probes``): the continuum's mean
    over the pocket, and the one mean that equals p_EOS whenever each particle follows the EOS, however unevenly the
    pocket is strained. The particle mean Σ p_i / N, which exceeds p_EOS by the strain's spread, is reported beside
    it.
    """
    _, p_pocket = res.region_volume_pressure("pocket")
    _, p_mean = res.probe("pocket")
    _, area = res.region_area("pocket")
    _, count = res.region_count("pocket")
    k = int(np.argmax(p_pocket))
    p_eos = eos.layer_pressure(count[k] * prm.l0**2 / area[k], *gas_eos(prm))

    def off_eos(p):
        return float(abs(p / p_eos - 1)) if p_eos else float("inf")

    return {"pocket_peak_pa": float(p_pocket[k]), "pocket_eos_pa": float(p_eos),
            "pocket_eos_rel_error": off_eos(p_pocket[k]),
            "pocket_particle_mean_pa": float(p_mean[k]), "pocket_particle_mean_rel_error": off_eos(p_mean[k]),
            "pocket_particles": int(count[k]), "pocket_area_m2": float(area[k]),
            "at_time_s": float(res.records.time[k])}


def liquid_impact(overrides=None, out_dir: Path | None = None, tolerance: float = 0.25) -> dict[str, Any]:
    """Liquid impact with and without gas: acoustic peak ratio, cushioning and the pocket's equation of state."""
    sim_v, res_v, stop_v = impact_run(False, overrides)
    sim_g, res_g, stop_g = impact_run(True, overrides)
    prm = sim_g.config.params
    acoustic = sim_v.setup.scales["acoustic"]
    # the centre sensor (wall_0) sees the first, one-dimensional contact; off-centre sensors see the expanding
    # contact edge, where a curved front can exceed rho_l c_l V (their peaks are reported beside it)
    peak_v = _largest(res_v.records.probes[:, 0])
    peak_g = _largest(res_g.records.probes[:, 0])
    sensor_peaks = {name: float(np.max(res_v.probe(name)[1])) for name in res_v.probe_names}
    ratio = peak_v / acoustic
    eos = pocket_eos(res_g, prm) if len(res_g.records.time) else {}
    completed = stop_v is None and stop_g is None
    cushioned = bool(peak_g < peak_v)
    passed = bool(completed and cushioned and abs(ratio - 1) <= tolerance and eos.get("pocket_eos_rel_error", 1) <= 0.10)
    if out_dir:
        curves = [(res_v.records.time * 1e3, res_v.records.probes[:, 0] / acoustic, "no gas, centre", "line")]
        if len(res_g.records.time):
            curves.append((res_g.records.time * 1e3, res_g.records.probes[:, 0] / acoustic, "gas, centre", "line"))
            curves.append((res_g.records.time * 1e3, res_g.region_volume_pressure("pocket")[1] / acoustic,
                           "gas pocket (volume mean)", "line"))
        plotting.comparison(curves, Path(out_dir) / "liquid_impact.png", "t [ms]", "p / (rho_l c_l V)",
                            "Liquid impact on a wall, with and without gas")
    return {
        "metric": "relative error of the no-gas peak wall pressure vs rho_l c_l V",
        "value": abs(ratio - 1),
        "tolerance": tolerance,
        "passed": passed,
        "acoustic_pa": acoustic,
        "peak_no_gas_pa": peak_v,
        "peak_ratio_no_gas": ratio,
        "sensor_peaks_no_gas_pa": sensor_peaks,
        "peak_gas_pa": peak_g,
        "cushion_ratio": peak_g / peak_v,
        "stopped_no_gas": stop_v,
        "stopped_gas": stop_g,
        "steps": {"no_gas": len(res_v.records.time), "gas": len(res_g.records.time)},
        "n_ratio_max": {"no_gas": _largest(res_v.records.n_ratio_max), "gas": _largest(res_g.records.n_ratio_max)},
        "area_change": {"no_gas": _area_change(res_v, res_v.phase_names), "gas": _area_change(res_g, res_g.phase_names)},
        **eos,
        "n_particles": sim_g.n_particles,
    }


# halving l0 down to 1.25 mm, where the jet root (thickness δ ≈ 0.053 c at 30°, 0.021 c at 20°) is δ/l0 =
# 1.3–4.1 (30°) and 0.5–1.6 (20°) over the taps up to 0.65 b; at 10 and 7.5 mm a 10 mm tap holds one or two
# wall particles
WEDGE_RESOLUTIONS = (0.005, 0.0025, 0.00125)
WEDGE_ANGLES = (20.0, 30.0)
WEDGE_TAP = 0.01  # [m] face-tap length: a 10 mm transducer, the coarsest l0, the same at every resolution
WEDGE_SENSORS = tuple(round(0.20 + 0.05 * k, 2) for k in range(13))  # sensor and tap centres, fractions of b
WEDGE_CP_SENSORS = (0.25, 0.5, 0.75)  # the ones whose time maxima give the validation's C_pmax
WEDGE_PROFILE_UP_TO = 0.65  # taps up to this fraction of b cover xi >= 0.82 before 0.8 t_chine


def wedge_overrides(deadrise: float, l0: float) -> list[str]:
    """The validation's constant-speed entry: gravity off, c_l = 50 m/s, prescribed V, 10 mm taps at WEDGE_SENSORS."""
    return [f"l0={l0}", f"deadrise={deadrise}", "gravity=0", "cs=50", "motion=prescribed", f"sensor_tap={WEDGE_TAP}",
            "params.sensors=[" + ", ".join(map(str, WEDGE_SENSORS)) + "]", "run.progress=false"]


def similarity_profile(t, signals, centres, contact_speed: float, t_end: float, grid):
    """(mean, rows): each tap's signal read at ξ = x_tap / (ċ t), t in (0, t_end], linearly interpolated onto
    ``grid`` (NaN where a tap has no sample), one row per tap, and the mean of the rows. In a similarity flow
    p/(½ρV²) = f(ξ) every row samples the same f, so the mean is f averaged over the taps."""
    ok = (t > 0) & (t <= t_end)
    rows = []
    for s, x in zip(signals, centres):
        xi = x / (contact_speed * t[ok])
        order = np.argsort(xi)
        rows.append(np.interp(grid, xi[order], np.asarray(s)[ok][order], left=np.nan, right=np.nan))
    rows = np.array(rows)
    return np.mean(rows, axis=0), rows


def _fit_through_origin(t, f) -> float:
    """k minimising Σ (f − k t)²."""
    return float(np.sum(t * f) / np.sum(t * t))


def _wedge_profile(t, measured, composite, centres, fractions, contact_speed, t_end) -> dict[str, Any]:
    """C_pmax read from the taps up to WEDGE_PROFILE_UP_TO b as a similarity profile (``similarity_profile``), and
    Wagner's composite read the same way; the spread of the taps (their standard deviation over the mean) where the
    measured profile peaks says how well they collapse onto one profile. ``profile_curves`` holds (ξ grid, mean,
    composite mean, each tap's row) for plotting."""
    use = np.asarray(fractions) <= WEDGE_PROFILE_UP_TO + 1e-9
    if use.sum() < 2:
        return {}
    grid = np.linspace(1.01 * np.max(centres[use]) / (contact_speed * t_end), 1.5, 400)
    prof, rows = similarity_profile(t, measured[use], centres[use], contact_speed, t_end, grid)
    prof_c, _ = similarity_profile(t, composite[use], centres[use], contact_speed, t_end, grid)
    top = int(np.nanargmax(prof))
    return {"profile_curves": (grid, prof, prof_c, rows), "cp_profile_max": float(prof[top]),
            "cp_profile_xi": float(grid[top]),
            "cp_profile_tap_spread": float(np.std(rows[:, top]) / prof[top]),
            "cp_profile_composite_max": float(np.nanmax(prof_c)),
            "cp_profile_composite_xi": float(grid[int(np.nanargmax(prof_c))]),
            "profile_taps": int(use.sum()), "profile_xi_from": float(grid[0])}


def wedge_run(deadrise: float, l0: float, overrides=None) -> dict[str, Any]:
    """One constant-speed wedge entry: force slope and sensor C_pmax (see the module docstring)."""
    from .scenes.slamming import (ZHAO_FALTINSEN_CPMAX, von_karman_force_coefficient, wagner_contact_speed,
                                  wagner_force_coefficient, wagner_tap_cp)

    base = wedge_overrides(deadrise, l0)
    probe = _sim("wedge_entry", base, overrides)
    t_end = 0.8 * probe.setup.scales["t_chine"]
    sim = _sim("wedge_entry", base + [f"run.t_end={t_end}", "run.output_interval=0"], overrides)
    res = sim.run()
    prm, sc = sim.config.params, sim.setup.scales
    body = res.body("wedge")
    t, force = body["time"], body["fy"]
    late = (t >= 0.25 * t_end) & (t <= t_end)
    # dF/dt from a straight-line fit (the discrete apex, about l0 wide, adds an offset at entry), and the
    # through-origin fit F = k t beside it
    k = float(np.polyfit(t[late], force[late], 1)[0]) / (prm.rho * prm.speed**3)
    k0 = _fit_through_origin(t[late], force[late]) / (prm.rho * prm.speed**3)
    k_vk, k_w = von_karman_force_coefficient(deadrise), wagner_force_coefficient(deadrise)
    contact_speed = wagner_contact_speed(deadrise, prm.speed)
    window = 2 * l0 / contact_speed
    q = sc["dynamic_pressure"]
    # the run ends on the first step at or after t_end: the peaks are taken up to t_end (before the chines)
    until = t <= t_end
    fractions = np.asarray(prm.sensors, float)
    # probe k of each kind sits at fractions[k]; C_pmax from those at WEDGE_CP_SENSORS (all, if none is there)
    pick = [k for k, f in enumerate(fractions) if np.any(np.isclose(f, WEDGE_CP_SENSORS))]
    pick = pick or list(range(len(fractions)))
    sensors = [n for n in res.probe_names if "tap_" not in n]
    taps = [n for n in res.probe_names if "tap_" in n]
    cp = [float(np.max(moving_average(*res.probe(sensors[k]), window)[until])) / q for k in pick]
    cp_raw = [float(np.max(res.probe(sensors[k])[1][until])) / q for k in pick]
    tap_length = float(prm.sensor_tap)
    tap_window = tap_length / contact_speed
    # every tap's signal averaged over the time Wagner's contact point takes to cross it, and the same taps, read
    # the same way, in Wagner's composite solution (what they would read in the continuum)
    centres = np.array([pr.x - prm.tank_width / 2 for pr in sim.setup.probes if "tap_" in pr.name])
    measured = np.array([moving_average(*res.probe(n), tap_window) / q for n in taps]).reshape(len(taps), len(t))
    composite = np.array([moving_average(t, wagner_tap_cp(t, x, 0.5 * tap_length, deadrise, prm.speed), tap_window)
                          for x in centres]).reshape(len(taps), len(t))
    tap_max = [float(np.max(m[until])) for m in measured]  # each tap's time maximum, the validation's reading
    cp_tap = [tap_max[k] for k in pick if taps]
    cp_tap_raw = [float(np.max(res.probe(taps[k])[1][until])) / q for k in pick if taps]
    cp_tap_wagner = [float(np.max(composite[k][until])) for k in pick if taps]
    profile = _wedge_profile(t, measured, composite, centres, fractions, contact_speed, t_end) if taps else {}
    # the largest wall-particle pressure on the wedge at each step (it sits at the wetting front, see docs/findings.md)
    face_peak = float(np.median(body["peak_pressure"][late & until])) / q
    ref = ZHAO_FALTINSEN_CPMAX[deadrise]
    cp_max = float(np.mean(cp_tap)) if taps else float("nan")
    if profile:
        profile["cp_profile_rel_error"] = abs(profile["cp_profile_max"] / ref - 1)
        # the validation's reading (each tap's time maximum) over the same taps: a mean over ten taps, not three
        ten = float(np.mean([m for f, m in zip(fractions, tap_max) if f <= WEDGE_PROFILE_UP_TO + 1e-9]))
        profile["cp_max_profile_taps"] = ten
        profile["cp_rel_error_profile_taps"] = abs(ten / ref - 1)
    return {"deadrise": deadrise, "l0": l0, "n_particles": sim.n_particles, "steps": len(t),
            "wall_s": round(res.wall_s, 2), **_timing(res), "force_slope": k, "von_karman": k_vk, "wagner": k_w,
            "position": (k - k_vk) / (k_w - k_vk), "force_slope_through_origin": k0,
            "position_through_origin": (k0 - k_vk) / (k_w - k_vk), "cp_max": cp_max,
            "cp_taps": cp_tap, "cp_taps_raw": cp_tap_raw, "tap_length": tap_length,
            "cp_taps_wagner_composite": cp_tap_wagner,
            "cp_taps_all": {f"{f:g}": m for f, m in zip(fractions, tap_max)},
            "cp_taps_over_wagner_composite": cp_max / float(np.mean(cp_tap_wagner)) if taps else float("nan"),
            **profile,
            "cp_max_2l0_sensors": float(np.mean(cp)), "cp_sensors": cp, "cp_sensors_raw": cp_raw,
            "cp_face_peak_median": face_peak, "cp_ref": ref, "cp_rel_error": abs(cp_max / ref - 1),
            "cp_rel_error_2l0_sensors": abs(float(np.mean(cp)) / ref - 1),
            "curve": (t[until] / sc["t_chine"],
                      moving_average(t, force, window)[until] / (k_w * prm.rho * prm.speed**3 * sc["t_chine"]))}


def wedge_wagner(overrides=None, out_dir: Path | None = None, tolerance: float = 0.15,
                 resolutions=WEDGE_RESOLUTIONS, angles: tuple[float, ...] = WEDGE_ANGLES) -> dict[str, Any]:
    """Wedge entry at constant speed: force between von Kármán and Wagner, C_pmax vs Zhao & Faltinsen, at each
    deadrise of ``angles`` (degrees)."""
    rows = [wedge_run(beta, l0, overrides) for beta in angles for l0 in resolutions]
    finest = [r for r in rows if r["l0"] == resolutions[-1]]
    worst = max(r["cp_rel_error"] for r in finest)
    between = all(0.0 <= r["position"] <= 1.0 for r in finest)
    if out_dir:
        curves = [(*r["curve"], f"beta {r['deadrise']:g} deg, l0 = {r['l0']:g} m", "line") for r in rows]
        curves.append(([0.0, 0.8], [0.0, 0.8 * 4 / math.pi**2], "von Karman", "line"))
        curves.append(([0.0, 0.8], [0.0, 0.8], "Wagner", "line"))
        plotting.comparison(curves, Path(out_dir) / "wedge_force.png", "t / t_chine (Wagner)",
                            "F / F_Wagner(t_chine), averaged over 2 l0",
                            "Wedge entry at constant speed: vertical force per unit span")
        for r in finest:
            if "profile_curves" in r:
                plotting.wedge_profile(r, Path(out_dir) / f"wedge_profile_{r['deadrise']:g}deg.png")
    for r in rows:
        r.pop("curve", None)
        r.pop("profile_curves", None)
    return {
        "metric": "relative error of C_pmax vs Zhao & Faltinsen at the finest l0, worst deadrise",
        "value": worst,
        "tolerance": tolerance,
        "passed": bool(worst <= tolerance and between),
        "force_between_von_karman_and_wagner": between,
        "runs": rows,
        "n_particles": finest[-1]["n_particles"],
    }


PLATE_SPEEDS = (2.0, 3.0, 4.0)


def cushion_bound(mass: float, speed: float, gap: float, width: float, stiffness: float, gamma: float = 1.4,
                  gravity: float = 9.81) -> tuple[float, float]:
    """(h_min, p_max) when no air escapes: ½ M V0² + M g (h0 − h) = B E(h0/h) at h = h_min, E the energy the gas
    layer stores (``jcmps.eos.layer_energy``: the adiabat p_atm((h0/h)^γ − 1) with ``stiffness`` = p_atm, or with
    γ = 0 the solver's linear EOS ρ_g c² (h0/h − 1) with ``stiffness`` = ρ_g c²), p_max its pressure at h_min
    (METHOD.md section 6), solved by bisection in log h."""
    def work(h):
        return width * eos.layer_energy(gap / h, gap, gamma, stiffness)

    def excess(h):
        return work(h) - (0.5 * mass * speed**2 + mass * gravity * (gap - h))

    lo, hi = 1e-12 * gap, gap
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
    h_min = math.sqrt(lo * hi)
    return h_min, eos.layer_pressure(gap / h_min, gamma, stiffness)


def plate_cushion_figures(sim: Simulation, res, speed: float) -> dict[str, float]:
    """A plate run with air: the cushion's peak (the mean pressure of the gas under the plate, probe ``cushion``)
    and the no-escape bound of the run's own gas EOS (``cushion_bound``) with its gap h_min."""
    prm = sim.config.params
    gamma, stiffness = gas_eos(prm)
    h_min, bound = cushion_bound(prm.mass, speed, prm.gap, prm.plate_width, stiffness, gamma, prm.gravity)
    _, p_cushion = res.probe("cushion")
    cushion = float(np.max(p_cushion)) if len(p_cushion) else float("nan")
    return {"cushion_bound_pa": bound, "cushion_bound_h_min_m": h_min, "cushion_peak_pa": cushion}


def plate_run(air: bool, speed: float, overrides):
    sim = _sim("plate_drop", [f"air={str(air).lower()}", f"speed={speed}", "run.progress=false"], overrides)
    res, stop = _run_to_stop(sim)
    peak = float(np.max(res.records.probes)) if len(res.records.time) else float("nan")
    body = res.body("plate")
    prm = sim.config.params
    dt = sim.dt * np.asarray(res.records.dt_ratio)  # each step's own Δt (they differ with scheme.adaptive_dt)
    # momentum balance of the plate: M ΔV against Σ (M g + F) Δt
    impulse = float(np.sum((prm.mass * -prm.gravity + body["fy"]) * dt))
    change = prm.mass * (float(body["v"][-1]) + prm.speed) if len(body["v"]) else 0.0
    balance = abs(change - impulse) / max(abs(impulse), 1e-30)
    return sim, res, stop, peak, balance


def plate_cushion(overrides=None, out_dir: Path | None = None, tolerance: float = 0.01,
                  speeds: tuple[float, ...] = PLATE_SPEEDS) -> dict[str, Any]:
    """Flat plate on water with and without the air cushion (see the module docstring): with air at ``speeds``,
    in void at the middle one; the peak's speed exponent needs three speeds."""
    runs = []
    middle = speeds[len(speeds) // 2]
    for air, speed in [(False, middle)] + [(True, v) for v in speeds]:
        sim, res, stop, peak, balance = plate_run(air, speed, overrides)
        prm = sim.config.params
        row = {"air": air, "speed": speed, "peak_pa": peak, "acoustic_pa": sim.setup.scales["acoustic"],
               "stopped": stop, "steps": len(res.records.time), "momentum_balance_error": balance,
               "wall_s": round(res.wall_s, 2), "n_particles": sim.n_particles}
        if air:
            row.update(plate_cushion_figures(sim, res, speed))
        runs.append(row)
        if out_dir and speed == middle:
            b = res.body("plate")
            plotting.comparison([(b["time"] * 1e3, b["peak_pressure"] / 1e3, "largest plate pressure", "line"),
                                 (res.records.time * 1e3, res.records.probes[:, 0] / 1e3, "centre sensor", "line")],
                                Path(out_dir) / f"plate_{'air' if air else 'void'}.png", "t [ms]", "p [kPa]",
                                f"Plate drop at {speed:g} m/s, {'with air' if air else 'in void'}")
    void, with_air = runs[0], runs[1:]
    done = [r for r in with_air if r["stopped"] is None]
    exponent = float("nan")
    if len(done) >= 3:
        exponent = float(np.polyfit(np.log([r["speed"] for r in done]), np.log([r["peak_pa"] for r in done]), 1)[0])
    same = next(r for r in with_air if r["speed"] == void["speed"])
    balance = max(r["momentum_balance_error"] for r in runs)
    passed = bool(all(r["stopped"] is None for r in runs) and same["peak_pa"] < void["peak_pa"]
                  and same["peak_pa"] < same["acoustic_pa"]
                  and all(r["cushion_peak_pa"] <= r["cushion_bound_pa"] for r in done)
                  and balance <= tolerance)
    return {
        "metric": "plate momentum balance: |M dV - sum (M g + F) dt| / |sum (M g + F) dt|, worst run",
        "value": balance,
        "tolerance": tolerance,
        "passed": passed,
        "peak_exponent": exponent,
        "runs": runs,
        "n_particles": runs[-1]["n_particles"],
    }


CASES: dict[str, Callable[..., dict[str, Any]]] = {
    "hydrostatic": hydrostatic,
    "dambreak_ko": dambreak_ko,
    "dambreak_lobovsky": dambreak_lobovsky,
    "piston": piston,
    "gas_column": gas_column,
    "two_layer": two_layer,
    "liquid_impact": liquid_impact,
    "wedge_wagner": wedge_wagner,
    "plate_cushion": plate_cushion,
}


# the cases that run a series of l0: those that take ``resolutions``
CONVERGENCE_CASES = tuple(n for n, f in CASES.items() if "resolutions" in inspect.signature(f).parameters)


def parse_resolutions(text: str) -> tuple[float, ...]:
    """``"0.005,0.0025"`` → (0.005, 0.0025): positive l0 [m], coarsest first; a clear ConfigError otherwise."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"--resolutions {text!r}: expected comma-separated spacings in metres, "
                          "e.g. 0.005,0.0025") from None
    if len(values) < 2:
        raise ConfigError(f"--resolutions {text!r}: give at least two spacings, so that a convergence is measured")
    if any(not (v > 0 and math.isfinite(v)) for v in values):
        raise ConfigError(f"--resolutions {text!r}: every spacing must be positive and finite")
    if any(b >= a for a, b in zip(values, values[1:])):
        raise ConfigError(f"--resolutions {text!r}: list the spacings from coarsest to finest, each below the last")
    return values


def run_case(name: str, overrides=None, out_dir: str | Path | None = None,
             resolutions: tuple[float, ...] | None = None, **options) -> dict[str, Any]:
    """Run validation case ``name`` and return its JSON-ready result. ``resolutions`` (coarsest first) replaces
    the l0 series of a convergence case (``CONVERGENCE_CASES``); the metric is read at the last, finest one.
    ``options`` go to the case's function as they are (e.g. ``speeds`` of ``plate_cushion``)."""
    if name not in CASES:
        raise ConfigError(f"unknown validation case {name!r}; cases: {', '.join(CASES)}")
    extra = dict(options)
    if resolutions is not None:
        if name not in CONVERGENCE_CASES:
            raise ConfigError(f"--resolutions applies to {', '.join(CONVERGENCE_CASES)}, not {name!r} "
                              "(set its single spacing with --set l0=...)")
        extra["resolutions"] = tuple(resolutions)
    if out_dir:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = CASES[name](overrides=overrides, out_dir=Path(out_dir) if out_dir else None, **extra)
    wall = time.perf_counter() - t0
    return {"case": name, "metric": res.pop("metric"), "value": res.pop("value"), "tolerance": res.pop("tolerance"),
            "passed": res.pop("passed"), "wall_s": round(wall, 2), "n_particles": res.pop("n_particles"), **res}


# --- every case: jcmps validate all ---------------------------------------------------------------------------

SUMMARY_FIELDS = ("case", "metric", "value", "tolerance", "passed", "wall_s", "n_particles")


def _write_json(path: Path, obj) -> None:
    """Write JSON next to ``path`` and rename it into place: a killed run never leaves a half-written file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1) + "\n")
    os.replace(tmp, path)


def _not_run(name: str, status: str = "not run", error: str | None = None) -> dict[str, Any]:
    row = {"case": name, "metric": None, "value": None, "tolerance": None, "passed": None, "wall_s": None,
           "n_particles": None, "status": status}
    if error is not None:
        row["error"] = error
    return row


def case_file(out_dir: str | Path, name: str) -> Path:
    return Path(out_dir) / f"{name}.json"


def collect(out_dir: str | Path, names=None) -> list[dict[str, Any]]:
    """The rows of ``DIR/<case>.json`` for every case (``names``, default ``CASES``); a case without its file is
    a row with ``status`` "not run" and no value."""
    rows = []
    for name in names if names is not None else CASES:
        f = case_file(out_dir, name)
        rows.append({**json.loads(f.read_text()), "status": "done"} if f.exists() else _not_run(name))
    return rows


def _cell(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|")


def results_markdown(rows: list[dict[str, Any]]) -> str:
    """One Markdown table: case, metric, value, tolerance, passed, wall_s, n_particles (and a status column)."""
    head = ["case", "metric", "value", "tolerance", "passed", "wall_s", "n_particles", "status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        status = r.get("status", "done")
        if status == "error":
            status = f"error: {r.get('error', '')}"[:200]
        lines.append("| " + " | ".join([_cell(r.get(k)) for k in head[:-1]] + [_cell(status)]) + " |")
    return "\n".join(lines) + "\n"


def write_results(out_dir: str | Path, rows: list[dict[str, Any]]) -> None:
    """``DIR/results.json`` ({"rows": [...], "passed": ..., "not_run": [...]}) and ``DIR/results.md``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"rows": rows, "cases": len(rows),
           "passed": sum(r.get("passed") is True for r in rows),
           "failed": [r["case"] for r in rows if r.get("passed") is False],
           "not_run": [r["case"] for r in rows if r.get("status") in ("not run", "error")]}
    _write_json(out / "results.json", doc)
    (out / "results.md").write_text(results_markdown(rows))


def run_all(out_dir: str | Path, overrides=None, force: bool = False,
            log: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run every case in ``CASES`` at its validation settings; after each, write ``DIR/<case>.json``. A case
    whose file exists is read, not rerun (``force`` reruns it). A case that raises (missing reference data, a
    crash) is a row with ``status`` "error" and no file, so the next run tries it again. Ends with
    ``write_results``; returns the rows in ``CASES`` order."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = log or (lambda line: None)
    rows = []
    for name in CASES:
        f = case_file(out, name)
        if f.exists() and not force:
            say(f"jcmps: validate {name}: done before, read from {f}")
            rows.append({**json.loads(f.read_text()), "status": "done"})
            continue
        say(f"jcmps: validate {name}: running")
        try:
            res = run_case(name, overrides, out)
        except Exception as err:  # noqa: BLE001 - one case's failure must not lose the others
            say(f"jcmps: validate {name}: error: {type(err).__name__}: {err}")
            rows.append(_not_run(name, "error", f"{type(err).__name__}: {err}"))
            continue
        _write_json(f, res)
        say(f"jcmps: validate {name}: {'PASS' if res['passed'] else 'FAIL'} value {res['value']:.4g} "
            f"(tolerance {res['tolerance']:g}), {res['wall_s']} s")
        rows.append({**res, "status": "done"})
    write_results(out, rows)
    return rows
