"""Follow one particle step by step through a run that blows up: where it is, what its row of the PPE sees.

    python3 benchmarks/courant_anatomy.py [--scene dam_break] [--particle 2928] [--start 195] [--steps 20]
                                          [--set key=value ...]

Runs ``--start`` steps in one compiled chunk, then one step at a time, and prints one line per step for the
particle: time, position, velocity, n_i/n0, its free-surface flag, its pressure and PPE source, the kinds
(0 fluid, 1 wall, 2 dummy) and distances (in l0) of its five nearest particles, the largest pressure in the tank,
and the CG iterations. The defaults are the Lobovsky dam break at l0 = 1 cm and Courant 0.5, whose run stops at the
far-wall impact (docs/findings.md, "Wall-pressure noise", Courant 0.5).
"""

from __future__ import annotations

import argparse

import numpy as np

from jcmps import step as stepmod
from jcmps.integrate import run_chunk
from jcmps.simulation import Simulation, load_config

BASE = ["l0=0.01", "cs=1500.0", "sensor_face=0.005", "run.progress=false", "run.courant=0.5"]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="dam_break")
    ap.add_argument("--particle", type=int, default=2928)
    ap.add_argument("--start", type=int, default=195, help="steps run in one chunk before the single steps")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="after the defaults above")
    args = ap.parse_args(argv)
    sim = Simulation(load_config(args.scene, BASE + args.set))
    state, phys, model = sim.state, sim.physics, sim.model
    i = args.particle
    print(f"{state.pos.shape[1]} particles, dt = {float(phys.dt):.4g} s")
    state, _ = run_chunk(state, phys, model, args.start)
    for _ in range(args.steps):
        ctx = stepmod.step(state, phys, model, phys.dt, upto="ppe_solve")
        p, pos, vel = np.asarray(ctx["p"]), np.asarray(state.pos), np.asarray(state.vel)
        n_ratio = np.asarray(ctx["geo"]["n_small"])[i] / model.n0_n
        dist = np.hypot(pos[0] - pos[0, i], pos[1] - pos[1, i])
        near = np.argsort(dist)[1:6]
        print(f"step {int(state.step)} t = {float(state.time):.4f} s  r = ({pos[0, i]:.4f}, {pos[1, i]:.4f})  "
              f"u = ({vel[0, i]:.2f}, {vel[1, i]:.2f})  n/n0 = {n_ratio:.3f}  "
              f"surface = {bool(np.asarray(ctx['surface'])[i])}  p = {p[i]:.0f}  "
              f"S = {float(np.asarray(ctx['source'])[i]):.1f}  near kinds {np.asarray(state.kind)[near].tolist()} "
              f"at {np.round(dist[near] / model.l0, 2).tolist()} l0  max p = {p.max():.0f}  "
              f"CG {int(ctx['sol'].iters)}", flush=True)
        state, _ = run_chunk(state, phys, model, 1)
        if not np.all(np.isfinite(np.asarray(state.pos))):
            print("non-finite positions: stop")
            break


if __name__ == "__main__":
    main()
