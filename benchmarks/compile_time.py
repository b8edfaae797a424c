"""Compile time of the step, phase by phase: one JSON line per prefix of the step (``step(..., upto=NAME)``, the
timing hook of ``jcmps.step``) and one for the whole step, with its trace-and-lower time, XLA compile time and
the size of the lowered program (lines of StableHLO text).

Usage: ``python3 benchmarks/compile_time.py [SCENE] [--set KEY=VALUE ...]`` (default: hydrostatic at l0 = 4 cm;
compile time hardly depends on the particle count). The difference between consecutive lines is what a phase adds.
Time one thing at a time: the figures move with the load of the machine.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import jax

import jcmps  # noqa: F401  (float64)
from jcmps.simulation import Simulation, load_config
from jcmps.step import PHASES, step


def prefix_cost(model, state, phys, upto: str | None) -> dict:
    """Trace + lower, then compile, ``step`` stopped after ``upto`` (None: the whole step)."""
    f = jax.jit(lambda s, p: step(s, p, model, p.dt, upto=upto))
    t = time.perf_counter()
    lowered = f.lower(state, phys)
    t_lower = time.perf_counter() - t
    t = time.perf_counter()
    lowered.compile()
    t_compile = time.perf_counter() - t
    return {"upto": upto or "whole step", "trace_lower_s": round(t_lower, 3), "compile_s": round(t_compile, 3),
            "hlo_lines": lowered.as_text().count("\n")}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="hydrostatic")
    ap.add_argument("--set", action="append", default=None, help="configuration override KEY=VALUE")
    args = ap.parse_args(argv)
    overrides = args.set if args.set is not None else (["l0=0.04"] if args.scene == "hydrostatic" else [])
    warnings.filterwarnings("ignore", category=UserWarning)
    sim = Simulation(load_config(args.scene, overrides + ["run.progress=false"]))
    for upto in list(PHASES) + [None]:
        row = prefix_cost(sim.model, sim.state, sim.physics, upto)
        print(json.dumps({"scene": args.scene, "n_particles": sim.n_particles, **row}), flush=True)


if __name__ == "__main__":
    main()
