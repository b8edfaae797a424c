"""The liquid front of a ``liquid_impact`` run before it reaches the wall: does it stay whole?

Reads the particle snapshots of a run file (``jcmps run liquid_impact --out FILE.h5``) and prints, per snapshot
(at most every ``--every`` seconds), as one JSON line each:

* ``front_nominal_mm``: where the body's lowest point would be at constant speed, gap + l0/2 − V t;
* ``lowest_liquid_mm``: the lowest liquid particle within 20 mm of the centre line;
* ``ahead``: the number of liquid particles more than 2 l0 below the nominal front (broken away from it);
* ``fastest_down_ms``: the largest downward liquid speed [m/s] (the body moves at V);
* ``wall_p_kpa``: the smallest and largest pressure of wall particles within the centre sensor's radius, and
  ``fluid_p_kpa`` the same for fluid particles (what the centre sensor averages).

Usage::

    jcmps run liquid_impact --set l0=0.0025 --set gas=true --set run.t_end=0.0046 \\
        --set run.output_interval=0.0001 --no-progress --out li25.h5
    python3 benchmarks/front_breakup.py li25.h5
"""

from __future__ import annotations

import argparse
import json
import tomllib

import h5py
import numpy as np

from jcmps.particles import FLUID, WALL
from jcmps.scenes.multiphase import build_liquid_impact
from jcmps.simulation import load_config


def snapshot_rows(path: str, every: float):
    with h5py.File(path, "r") as f:
        cfg = load_config(tomllib.loads(f.attrs["config"]))
        if cfg.scene != "liquid_impact":
            raise SystemExit(f"{path} is a {cfg.scene!r} run, not liquid_impact")
        p = cfg.params
        sensor = build_liquid_impact(p).probes[0]  # wall_0, the centre sensor the validation reads
        centre, radius = sensor.x, sensor.radius
        snaps = f["snapshots"]
        times = snaps["time"][:]
        last = -np.inf
        for s, t in enumerate(times):
            if t - last < every - 1e-12:
                continue
            last = t
            x, y, v, pr = (snaps[k][s] for k in ("x", "y", "v", "p"))
            kind, phase = snaps["kind"][s], snaps["phase"][s]
            liquid = (kind == FLUID) & (phase == 0)
            front = p.gap + p.l0 / 2 - p.speed * t
            near_axis = liquid & (np.abs(x - centre) < 0.02)
            at_sensor = np.hypot(x - centre, y - sensor.y) < radius
            walls, fluid = at_sensor & (kind == WALL), at_sensor & (kind == FLUID)

            def span(mask):
                return [float(pr[mask].min() / 1e3), float(pr[mask].max() / 1e3)] if mask.any() else None

            yield {"time_ms": float(t * 1e3), "front_nominal_mm": front * 1e3,
                   "lowest_liquid_mm": float(y[near_axis].min() * 1e3) if near_axis.any() else None,
                   "ahead": int(np.sum(liquid & (y < front - 2 * p.l0))),
                   "fastest_down_ms": float(-v[liquid].min()) if liquid.any() else None,
                   "wall_p_kpa": span(walls), "fluid_p_kpa": span(fluid)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_file")
    ap.add_argument("--every", type=float, default=2.5e-4, help="smallest time between printed snapshots [s]")
    args = ap.parse_args()
    for row in snapshot_rows(args.run_file, args.every):
        print(json.dumps(row))


if __name__ == "__main__":
    main()
