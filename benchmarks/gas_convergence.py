"""The liquid–gas convergence series of issue 27, one resumable command: JSON lines, one per finished case.

Cases (``--list`` prints them with their keys):

* ``liquid_impact`` at l0 = 4, 2.5 and 2 mm, three draws of c_l = 100 (1 ± 1e-5) at 4 mm: the no-gas and gas
  runs of ``jcmps.validate.liquid_impact`` (peaks, cushion ratio, the pocket against its EOS, stops);
* ``plate_drop`` with air at 2, 3 and 4 m/s and in void at 3 m/s, at l0 = 5 and 2.5 mm
  (``jcmps.validate.plate_run``: the peak, the cushion's peak, the no-escape bound of the run's own gas EOS);
* ``two_layer`` for 10 000 steps at its scene l0 (``jcmps.validate.two_layer``);
* ``dam_break_air`` at l0 = 1 cm, Courant 0.1, to 1 s, three draws of c_l = 1500 (1 ± 1e-6);
* ``piston`` at its finest validation l0 and ``gas_column`` (``jcmps.validate``).

Each line: case, key, l0, particles, the case's figures, outcome (completed / stopped, with the stop's message)
and wall_s. With ``--out FILE`` each finished case is appended to FILE and skipped when the command runs again, so
the series (hours on 2 cores) can be run in several sittings; ``--cases`` picks by key prefix (``plate``,
``liquid_impact@0.004``), ``--set`` passes overrides to every case and is part of its key.

    python3 benchmarks/gas_convergence.py --out gas_series.jsonl              # everything, resumable
    python3 benchmarks/gas_convergence.py --cases plate --set scheme.dynamic_stabilisation=true --out s.jsonl
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Callable

from resumable import emit, finished

from jcmps import validate
from jcmps.simulation import Simulation, load_config


def _draws(value: float, rel: float) -> tuple[float, ...]:
    return tuple(float(f"{v:.10g}") for v in (value, value * (1 + rel), value * (1 - rel)))


def _liquid_impact(l0: float, cs: float) -> Callable[[list[str]], dict[str, Any]]:
    def run(sets):
        r = validate.liquid_impact([f"l0={l0}", f"cs_liquid={cs!r}", *sets])
        keep = ("peak_no_gas_pa", "peak_gas_pa", "cushion_ratio", "peak_ratio_no_gas", "stopped_no_gas",
                "stopped_gas", "steps", "n_particles", "pocket_eos_rel_error", "pocket_peak_pa")
        out = {k: r[k] for k in keep if k in r}
        out["outcome"] = "completed" if r["stopped_gas"] is None and r["stopped_no_gas"] is None else "stopped"
        return out
    return run


def _plate(l0: float, air: bool, speed: float) -> Callable[[list[str]], dict[str, Any]]:
    def run(sets):
        sim, res, stop, peak, balance = validate.plate_run(air, speed, [f"l0={l0}", *sets])
        out = {"n_particles": sim.n_particles, "peak_pa": peak, "stopped": stop, "steps": len(res.records.time),
               "momentum_balance_error": balance, "outcome": "completed" if stop is None else "stopped"}
        if air:
            cushion = validate.plate_cushion_figures(sim, res, speed)
            out.update(cushion, cushion_ratio_to_bound=cushion["cushion_peak_pa"] / cushion["cushion_bound_pa"])
        return out
    return run


def _dam_break_air(cs: float) -> Callable[[list[str]], dict[str, Any]]:
    def run(sets):
        sim = Simulation(load_config("dam_break_air", ["l0=0.01", "run.courant=0.1", f"cs_liquid={cs!r}",
                                                        "run.t_end=1.0", "run.progress=false", *sets]))
        res, stop = validate._run_to_stop(sim)
        t = res.records.time
        return {"n_particles": sim.n_particles, "t_reached": float(t[-1]) if len(t) else 0.0, "stopped": stop,
                "outcome": "completed" if stop is None else "stopped"}
    return run


def _validation(fn: Callable, scene: str | None = None, steps: int = 0) -> Callable[[list[str]], dict[str, Any]]:
    """A validation case's scalar figures (``fn(overrides)``), run for ``steps`` steps at ``scene``'s Δt if given."""
    def run(sets):
        if scene is not None:
            sim = Simulation(load_config(scene, ["run.progress=false", *sets]))
            sets = [f"run.t_end={steps * sim.dt!r}", *sets]
        r = fn(sets)
        out = {k: v for k, v in r.items() if isinstance(v, (int, float, str, bool, type(None)))}
        out["outcome"] = "completed" if not r.get("stopped") else "stopped"
        return out
    return run


def cases() -> list[tuple[str, float | None, Callable[[list[str]], dict[str, Any]]]]:
    """(key, l0, run) of every case of the series."""
    out = []
    for cs in _draws(100.0, 1e-5):
        out.append((f"liquid_impact@0.004/cs_liquid={cs!r}", 0.004, _liquid_impact(0.004, cs)))
    for l0 in (0.0025, 0.002):
        out.append((f"liquid_impact@{l0}", l0, _liquid_impact(l0, 100.0)))
    for l0 in (0.005, 0.0025):
        out.append((f"plate@{l0}/void/3.0", l0, _plate(l0, False, 3.0)))
        for v in (2.0, 3.0, 4.0):
            out.append((f"plate@{l0}/air/{v}", l0, _plate(l0, True, v)))
    out.append(("two_layer/10000_steps", None, _validation(validate.two_layer, "two_layer", 10000)))
    for cs in _draws(1500.0, 1e-6):
        out.append((f"dam_break_air@0.01/cs_liquid={cs!r}", 0.01, _dam_break_air(cs)))
    finest = validate.PISTON_RESOLUTIONS[-1]
    out.append((f"piston@{finest}", finest, _validation(lambda o: validate.piston_resolution(finest, o)[0])))
    out.append(("gas_column", None, _validation(validate.gas_column)))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=[""], help="key prefixes of the cases to run (default: all)")
    ap.add_argument("--set", action="append", default=[], help="an override for every case (repeatable)")
    ap.add_argument("--out", type=Path, help="JSON-lines file: finished cases are appended and skipped on a rerun")
    ap.add_argument("--list", action="store_true", help="print the case keys and stop")
    args = ap.parse_args(argv)
    chosen = [c for c in cases() if any(c[0].startswith(p) for p in args.cases)]
    if args.list:
        for key, l0, _ in chosen:
            print(key)
        return
    done = finished(args.out, lambda row: (row["key"], tuple(row["set"])))
    for key, l0, run in chosen:
        if (key, tuple(args.set)) in done:
            continue
        t0 = time.perf_counter()
        row = {"case": key.split("@")[0].split("/")[0], "key": key, "l0": l0, "set": args.set, **run(list(args.set)),
               "wall_s": round(time.perf_counter() - t0, 1)}
        emit(row, args.out)


if __name__ == "__main__":
    main()
