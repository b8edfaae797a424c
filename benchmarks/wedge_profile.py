"""The wedge-entry face pressure as a similarity profile, against Wagner's composite solution.

Runs the constant-speed entry of ``jcmps validate wedge_wagner`` (gravity off, c_l = 50 m/s, up to 0.8 t_chine)
with 10 mm face taps at 0.20, 0.25, ..., 0.80 of the half-width b, and reads them two ways:

* **time maxima** (what the validation's C_pmax is): each tap's signal averaged over the time Wagner's contact
  point takes to cross it (10 mm / ċ), its largest value; the mean over the taps at 0.25, 0.5 and 0.75 b;
* **similarity profile**: in a similarity flow p/(½ρV²) = f(ξ), ξ = x / (ċ t), the same at every time, so each
  tap's averaged signal is one sample of f (through its footprint). Each is put on a common ξ grid (the range
  every tap up to 0.65 b covers before 0.8 t_chine, ξ ≥ 0.82) and averaged over the taps; its maximum and where it
  lies. The maximum does not depend on the scale of ξ (ċ), only on the flow being self-similar.

Both are also evaluated on Wagner's composite pressure through the same taps (``wagner_tap_cp``), read the same
way. Prints one JSON object; ``--out`` writes a PNG of the profile, each tap's trace and the composite's.

Usage::

    PYTHONPATH=. python3 benchmarks/wedge_profile.py [--deadrise 30] [--l0 0.005] [--out wedge_profile.png]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from jcmps.scenes.slamming import (ZHAO_FALTINSEN_CPMAX, von_karman_force_coefficient, wagner_force_coefficient,
                                   wagner_tap_cp)
from jcmps.simulation import Simulation, load_config
from jcmps.validate import WEDGE_TAP, moving_average

FRACTIONS = [round(0.20 + 0.05 * k, 2) for k in range(13)]
PROFILE_UP_TO = 0.65  # taps up to this fraction of b cover xi >= 0.82 before 0.8 t_chine


def similarity_profile(t, signals, centres, contact_speed: float, t_end: float, grid):
    """(len(grid),) the mean over the taps of each tap's signal read at ξ = x_tap / (ċ t), t in (0, t_end],
    linearly interpolated onto ``grid`` (NaN where a tap has no sample)."""
    ok = (t > 0) & (t <= t_end)
    rows = []
    for s, x in zip(signals, centres):
        xi = x / (contact_speed * t[ok])
        order = np.argsort(xi)
        rows.append(np.interp(grid, xi[order], s[ok][order], left=np.nan, right=np.nan))
    return np.mean(rows, axis=0), np.array(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--deadrise", type=float, default=30.0)
    ap.add_argument("--l0", type=float, default=0.005)
    ap.add_argument("--out", default=None, help="PNG of the profile")
    args = ap.parse_args()
    beta, l0 = args.deadrise, args.l0
    base = [f"l0={l0}", f"deadrise={beta}", "gravity=0", "cs=50", "motion=prescribed", f"sensor_tap={WEDGE_TAP}",
            "run.progress=false", "params.sensors=[" + ", ".join(map(str, FRACTIONS)) + "]"]
    probe = Simulation(load_config("wedge_entry", base))
    t_end = 0.8 * probe.setup.scales["t_chine"]
    sim = Simulation(load_config("wedge_entry", base + [f"run.t_end={t_end}", "run.output_interval=0"]))
    t0 = time.perf_counter()
    res = sim.run()
    wall = time.perf_counter() - t0
    q = sim.setup.scales["dynamic_pressure"]
    speed = sim.config.params.speed
    cdot = 0.5 * math.pi * speed / math.tan(math.radians(beta))
    window = WEDGE_TAP / cdot
    taps = [p for p in sim.setup.probes if "tap_" in p.name]
    centres = np.array([p.x - sim.config.params.tank_width / 2 for p in taps])
    fr = np.array(FRACTIONS)
    t = res.probe(taps[0].name)[0]
    measured = np.array([moving_average(t, res.probe(p.name)[1] / q, window) for p in taps])
    composite = np.array([moving_average(t, wagner_tap_cp(t, x, 0.5 * WEDGE_TAP, beta, speed), window)
                          for x in centres])
    until = t <= t_end
    three = np.isin(fr, [0.25, 0.5, 0.75])
    use = fr <= PROFILE_UP_TO + 1e-9
    lo = centres[use].max() / (cdot * t_end)
    grid = np.linspace(1.01 * lo, 1.5, 400)
    prof, rows = similarity_profile(t, measured[use], centres[use], cdot, t_end, grid)
    prof_c, _ = similarity_profile(t, composite[use], centres[use], cdot, t_end, grid)
    ref = ZHAO_FALTINSEN_CPMAX[beta]
    body = res.body("wedge")
    late = (body["time"] >= 0.25 * t_end) & (body["time"] <= t_end)
    k = float(np.polyfit(body["time"][late], body["fy"][late], 1)[0]) / (sim.config.params.rho * speed**3)
    k_vk, k_w = von_karman_force_coefficient(beta), wagner_force_coefficient(beta)
    out = {
        "deadrise": beta, "l0": l0, "n_particles": sim.n_particles, "steps": len(t), "wall_s": round(wall, 1),
        "cp_ref_zhao_faltinsen": ref,
        "cp_time_max_3_taps": float(np.mean(np.max(measured[three][:, until], axis=1))),
        "cp_time_max_3_taps_composite": float(np.mean(np.max(composite[three][:, until], axis=1))),
        "cp_profile_max": float(np.max(prof)), "cp_profile_xi": float(grid[np.argmax(prof)]),
        "cp_profile_max_composite": float(np.max(prof_c)), "cp_profile_xi_composite": float(grid[np.argmax(prof_c)]),
        "profile_taps": int(use.sum()), "xi_from": float(grid[0]),
        "force_position": (k - k_vk) / (k_w - k_vk),
    }
    out["cp_time_max_rel_error"] = out["cp_time_max_3_taps"] / ref - 1
    out["cp_profile_rel_error"] = out["cp_profile_max"] / ref - 1
    print(json.dumps(out))
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 4.5))
        for r in rows:
            ax.plot(grid, r, color="0.7", lw=0.6)
        ax.plot(grid, prof, color="C0", lw=1.6, label=f"mean of {int(use.sum())} taps (grey: each tap)")
        ax.plot(grid, prof_c, color="C1", lw=1.6, label="Wagner composite, same taps")
        ax.axhline(ref, color="k", ls="--", lw=0.8, label=f"Zhao & Faltinsen C_pmax {ref}")
        ax.set_xlabel("xi = x / (c_dot t)")
        ax.set_ylabel("C_p = p / (rho V^2 / 2), 10 mm taps")
        ax.set_title(f"Wedge {beta:g} deg, l0 = {l0 * 1e3:g} mm: face pressure in similarity coordinates")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.out, dpi=120)


if __name__ == "__main__":
    main()
