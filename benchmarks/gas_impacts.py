"""Gas-layer impacts against the no-escape bound of the solver's own gas EOS, as JSON lines (resumable).

The piston (a liquid column of height h on a gas layer e0 in a closed channel) struck at speed V, for each speed,
each gas EOS (linear, adiabatic γ = 1.4) and each resolution, run for ``--periods`` small-strain periods 2π/ω or
until it stops. Each case prints one JSON line: case, eos, v, l0, particles, outcome, cause, steps,
p_max (the gas region's volume-mean pressure), bound and e_min (``jcmps.eos.no_escape_bound``: the layer's
pressure and thickness once it holds the column's kinetic energy), ratio = p_max/bound, e_min/l0 (issue 27 asks
for p_max within the bound while the layer stays 3 l0 thick), wall_s.

With ``--out FILE`` each finished case is appended to FILE and skipped when the command is run again, so a long
series can be run in several sittings; ``--set KEY=VALUE`` passes overrides (e.g. ``scheme.dynamic_stabilisation=
true``) to every case, and they are part of the case's key.

    python3 benchmarks/gas_impacts.py --speeds 0.5 1 3 --l0 0.005 --out /tmp/impacts.jsonl
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from resumable import emit, finished

from jcmps import eos
from jcmps.driver import SimulationError
from jcmps.scenes.multiphase import gas_eos
from jcmps.simulation import Simulation, load_config

EOS = {"linear": [], "adiabatic": ["gamma_gas=1.4"]}


def case_key(row: dict) -> tuple:
    return row["eos"], row["v"], row["l0"], tuple(row["set"])


def run_case(name: str, v: float, l0: float, sets: list[str], periods: float) -> dict:
    t0 = time.perf_counter()
    over = [f"l0={l0}", f"v0={v}", "run.courant=0.1", "run.progress=false", "run.output_interval=0", *EOS[name], *sets]
    sim = Simulation(load_config("piston", over))
    prm = sim.config.params
    gamma, stiffness = gas_eos(prm)
    e_min, bound = eos.no_escape_bound(prm.rho_liquid * prm.liquid_height, v, prm.gas_thickness, gamma, stiffness)
    row = {"case": "piston_impact", "eos": name, "v": v, "l0": l0, "set": sets,
           "particles": sim.n_particles, "dt": sim.dt, "bound_pa": bound, "e_min_over_l0": e_min / sim.setup.l0}
    try:
        res = sim.run(t_end=periods * sim.setup.scales["period"])
        row.update(outcome="completed", cause="")
    except SimulationError as e:
        res = e.result
        row.update(outcome="stopped", cause=str(e)[:200])
    r = res.records
    _, p_gas = res.region_volume_pressure("gas") if r is not None and len(r.time) else (None, np.zeros(0))
    p_max = float(np.max(p_gas)) if len(p_gas) else math.nan
    row.update(steps=int(len(r.time)) if r is not None else 0, p_max_pa=p_max, ratio=p_max / bound,
               wall_s=round(time.perf_counter() - t0, 2))
    return row


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 3.0, 10.0, 30.0])
    ap.add_argument("--l0", type=float, nargs="+", default=[0.005])
    ap.add_argument("--eos", nargs="+", default=list(EOS), choices=list(EOS))
    ap.add_argument("--periods", type=float, default=1.0, help="run length in small-strain periods 2π/ω")
    ap.add_argument("--set", action="append", default=[], help="an override for every case (repeatable)")
    ap.add_argument("--out", type=Path, help="JSON-lines file: finished cases are appended and skipped on a rerun")
    args = ap.parse_args(argv)
    done = finished(args.out, case_key)
    for l0 in args.l0:
        for name in args.eos:
            for v in args.speeds:
                if (name, v, l0, tuple(args.set)) not in done:
                    emit(run_case(name, v, l0, list(args.set), args.periods), args.out)


if __name__ == "__main__":
    main()
