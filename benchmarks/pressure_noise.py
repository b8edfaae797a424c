"""Wall-pressure quality of the single-phase dam breaks and the tank at rest, read at fixed-face wall sensors,
unsmoothed.

Prints one JSON line per sensor and run; for the dam breaks: case, l0, draw (the sound speed), probe, raw peak p*
and its t*, the measured peak and its t*, noise [Pa], the raw sensor-2 in-band fraction, steps, wall_s.

* ``lobovsky``: the ``dam_break`` scene (Lobovsky et al. 2014, H = 0.3 m), sensors 1 and 2 (3 and 15 mm above the
  floor), read as wall sensors with 5 mm faces (``sensor_face``); p* = p/(ρgH), t* = t√(g/H); the band is the measured 2.5–97.5 % band of sensor 2, read over
  t* ∈ [2, 6].
* ``peer``: MPS-Basic's own dam break (column 0.25 × 0.5 m, tank 1.0 m, its Δt: 4e-4 s at l0 = 0.01, ∝ l0),
  one sensor 0.02 m above the floor on the far wall, as in ``../shared/peers`` (``--wall-height 1.4`` for the
  tall-wall run).
* ``hydrostatic``: the tank at rest (H = 0.3 m), its floor read by a wall sensor with a 2 cm face, 1 s; mean over
  t > 0.5 s relative to ρgH and the RMS of p minus that mean, also relative to ρgH (criterion: within 1 %, below
  0.5 %).

Noise: the standard deviation of p minus its centred 50 ms moving average over t ∈ [0.6, 1.0] s (sensor 2 of the
Lobovsky case, the one sensor of the peer case).

    python3 benchmarks/pressure_noise.py lobovsky --l0 0.01 --draws 3
    python3 benchmarks/pressure_noise.py hydrostatic --l0 0.01
    python3 benchmarks/pressure_noise.py peer --l0 0.01 0.005 [--set scheme.collision=true ...]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from jcmps import data, load_config
from jcmps.signals import moving_average
from jcmps.simulation import Simulation, SimulationError
from peer_case import peer_overrides

NOISE_WINDOW = (0.6, 1.0)  # s
NOISE_AVERAGE = 0.05  # s, centred moving average removed before the standard deviation
FACE = 0.005  # m, the sensors' face diameter: it fits sensor 1, centred 3 mm above the floor
HYDROSTATIC_FACE = 0.02  # m, the tank floor's sensor


def noise(t, p) -> float:
    """std of p − its centred NOISE_AVERAGE moving average over NOISE_WINDOW [Pa]."""
    win = (t >= NOISE_WINDOW[0]) & (t <= NOISE_WINDOW[1])
    if win.sum() < 10:
        return float("nan")
    return float(np.std((p - moving_average(t, p, NOISE_AVERAGE))[win]))


def run(scene: str, sets: list[str]):
    sim = Simulation(load_config(scene, sets))
    t0 = time.time()
    try:
        res, stop = sim.run(), None
    except SimulationError as err:
        res, stop = err.result, str(err)
    return sim, res, stop, time.time() - t0


def lobovsky(l0: float, cs: float, extra: list[str]) -> list[dict]:
    sets = [f"l0={l0}", f"cs={cs}", f"sensor_face={FACE}", "run.t_end=1.1", "run.progress=false"] + extra
    sim, res, stop, wall = run("dam_break", sets)
    prm = sim.config.params
    H, g, rho = prm.column_height, prm.gravity, prm.rho
    t = np.asarray(res.records.time)
    ts = t * math.sqrt(g / H)
    band = data.lobovsky_sensor2_band()
    win = (band[:, 0] >= 2.0) & (band[:, 0] <= 6.0)
    rows = []
    for name in ("sensor1", "sensor2"):
        meas = data.lobovsky_pressure(name)
        p = np.asarray(res.probe(name)[1])
        ps = p / (rho * g * H)
        k, km = int(np.argmax(ps)), int(np.argmax(meas[:, 1]))
        row = {"case": "lobovsky", "l0": l0, "cs": cs, "probe": name, "face_m": prm.sensor_face,
               "peak_p_star": float(ps[k]), "t_peak_star": float(ts[k]),
               "measured_peak_p_star": float(meas[km, 1]), "measured_t_peak_star": float(meas[km, 0]),
               "noise_pa": noise(t, p), "steps": len(t), "wall_s": round(wall, 1), "stopped": stop,
               "n_particles": sim.n_particles}
        if name == "sensor2":
            v = np.interp(band[win, 0], ts, ps)
            row["in_band_raw"] = float(np.mean((v >= band[win, 1]) & (v <= band[win, 3])))
        rows.append(row)
    return rows


def peer(l0: float, cs: float, wall_height: float, extra: list[str]) -> list[dict]:
    sets = peer_overrides(l0, 1.0, wall_height) + [f"cs={cs}"] + extra
    sim, res, stop, wall = run("dam_break", sets)
    t = np.asarray(res.records.time)
    p = np.asarray(res.probe("sensor1")[1])
    k = int(np.argmax(p))
    return [{"case": "peer", "l0": l0, "cs": cs, "wall_height": wall_height, "probe": "far wall, y = 0.02 m",
             "face_m": sim.config.params.sensor_face, "peak_pa": float(p[k]), "t_peak_s": float(t[k]),
             "noise_pa": noise(t, p), "t_end_reached": float(t[-1]) if len(t) else 0.0, "steps": len(t),
             "wall_s": round(wall, 1), "stopped": stop, "n_particles": sim.n_particles}]


def hydrostatic(l0: float, cs: float, extra: list[str]) -> list[dict]:
    sets = [f"l0={l0}", f"cs={cs}", f"sensor_face={HYDROSTATIC_FACE}", "run.t_end=1.0", "run.progress=false"] + extra
    sim, res, stop, wall = run("hydrostatic", sets)
    prm = sim.config.params
    scale = prm.rho * prm.gravity * prm.depth
    t = np.asarray(res.records.time)
    p = np.asarray(res.probe("bottom")[1])
    late = t > 0.5
    mean = float(np.mean(p[late])) if late.any() else float("nan")
    rms = float(np.sqrt(np.mean((p[late] - mean) ** 2))) if late.any() else float("nan")
    return [{"case": "hydrostatic", "l0": l0, "cs": cs, "probe": "bottom", "face_m": prm.sensor_face,
             "mean_error": mean / scale - 1.0, "rms": rms / scale, "steps": len(t), "wall_s": round(wall, 1),
             "stopped": stop, "n_particles": sim.n_particles}]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", choices=("lobovsky", "peer", "hydrostatic"))
    ap.add_argument("--l0", type=float, nargs="+", default=[0.01])
    ap.add_argument("--draws", type=int, default=1, help="runs at cs = 1500, 1500.001, 1499.999, ...")
    ap.add_argument("--wall-height", type=float, default=0.6, help="peer case: tank wall height [m]")
    ap.add_argument("--set", action="append", default=[], help="extra key=value overrides (repeatable)")
    args = ap.parse_args(argv)
    draws = [1500.0, 1500.001, 1499.999, 1500.002, 1499.998][: args.draws]
    for l0 in args.l0:
        for cs in draws:
            rows = peer(l0, cs, args.wall_height, args.set) if args.case == "peer" else \
                (lobovsky if args.case == "lobovsky" else hydrostatic)(l0, cs, args.set)
            for row in rows:
                row["set"] = args.set
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    sys.exit(main())
