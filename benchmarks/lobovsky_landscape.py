"""Loss landscape of the coarse Lobovsky fit (dam break l0 = 2 cm, sensor 2 vs the measured median), JSON lines.

    python benchmarks/lobovsky_landscape.py scan [--lowpass 0.02]           # loss over c_l and ν_l, τ = 0
    python benchmarks/lobovsky_landscape.py gradcheck --nu 1e-3 --tau -0.01  # autodiff vs central differences
    python benchmarks/lobovsky_landscape.py ensemble 1e-6,0 1e-3,0           # loss at (ν_l, τ) over c_l ∈ {99, 100, 100.1, 101}

The loss is ``jcmps.calibrate.history_loss`` of the σ-weighted, low-passed comparison that ``jcmps fit --lowpass``
uses (window 0.35–1.05 s, 200 bins). The ensemble's members differ only by a 1e-3…1e-2 change of the liquid's
artificial sound speed, which has no systematic effect: their spread is the loss's scatter from chaos alone.
Needs $JCMPS_DATA. Each 1335-step forward run takes 10–20 s on 2 shared cores.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from jcmps.calibrate import TIME_SHIFT, Measurement, history_loss
from jcmps.differentiable import Rollout
from jcmps.simulation import Simulation, load_config


def setup(args):
    sim = Simulation(load_config("dam_break", ["l0=0.02", "tank_width=1.62", "cs=100", "run.progress=false"]))
    ro = Rollout(sim, math.ceil(args.t_end / sim.dt - 1e-9), ["cs_liquid", "nu_liquid"])
    meas = Measurement.lobovsky("sensor2", band=True)
    if args.lowpass > 0:
        meas = meas.lowpass(args.lowpass)
    meas = meas.window(args.t0, args.t1).binned(args.bins)
    k = ro.probe_names.index("sensor2")
    return ro, meas, k


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("scan", "gradcheck", "ensemble"))
    ap.add_argument("points", nargs="*", help="ensemble: NU,TAU pairs")
    ap.add_argument("--lowpass", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=1.1)
    ap.add_argument("--t0", type=float, default=0.35)
    ap.add_argument("--t1", type=float, default=1.05)
    ap.add_argument("--bins", type=int, default=200)
    ap.add_argument("--nu", type=float, default=1e-3)
    ap.add_argument("--tau", type=float, default=-0.01)
    args = ap.parse_args()
    ro, meas, k = setup(args)

    def loss_at(cs, nu, tau):
        o = ro.forward({"cs_liquid": cs, "nu_liquid": nu})
        return float(history_loss(o.time, o.probes[:, k], meas, tau, 5))

    if args.what == "scan":
        grid = [(c, 1e-6) for c in (60, 80, 90, 100, 100.1, 101, 110, 120, 150, 200, 400)]
        grid += [(100.0, v) for v in (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)]
        for cs, nu in grid:
            t0 = time.perf_counter()
            print(json.dumps({"cs_liquid": cs, "nu_liquid": nu, "lowpass_s": args.lowpass,
                              "loss": loss_at(float(cs), nu, 0.0), "wall_s": round(time.perf_counter() - t0, 1)}),
                  flush=True)
    elif args.what == "gradcheck":
        v0 = {"cs_liquid": 100.0, "nu_liquid": args.nu}
        val, g = ro.value_and_grad(lambda o, e: history_loss(o.time, o.probes[:, k], meas, e[TIME_SHIFT], 5), v0,
                                   extra={TIME_SHIFT: args.tau})
        print(json.dumps({"loss": val, "autodiff": g}), flush=True)
        for p, steps in (("nu_liquid", (1e-6, 1e-4, 1e-2)), ("cs_liquid", (1e-6, 1e-2))):
            for h in steps:
                x = v0[p]
                vp = {**v0, p: x * (1 + h)}
                vm = {**v0, p: x * (1 - h)}
                fd = (loss_at(vp["cs_liquid"], vp["nu_liquid"], args.tau)
                      - loss_at(vm["cs_liquid"], vm["nu_liquid"], args.tau)) / (2 * h * x)
                print(json.dumps({"param": p, "rel_step": h, "fd": fd, "autodiff": g[p]}), flush=True)
        for h in (1e-4, 1e-3):
            fd = (loss_at(100.0, args.nu, args.tau + h) - loss_at(100.0, args.nu, args.tau - h)) / (2 * h)
            print(json.dumps({"param": TIME_SHIFT, "abs_step": h, "fd": fd, "autodiff": g[TIME_SHIFT]}), flush=True)
    else:
        for pt in args.points:
            nu, tau = (float(x) for x in pt.split(","))
            losses = [loss_at(cs, nu, tau) for cs in (99.0, 100.0, 100.1, 101.0)]
            print(json.dumps({"nu_liquid": nu, "time_shift": tau, "losses": losses, "mean": float(np.mean(losses)),
                              "std": float(np.std(losses, ddof=1))}), flush=True)


if __name__ == "__main__":
    main()
