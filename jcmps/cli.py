"""The ``jcmps`` command.

    jcmps run [SCENE] [--out FILE.h5] [--plot FILE.png] [--set key=value ...]
    jcmps run --resume FILE.h5
    jcmps scenes
    jcmps validate CASE [--json] [--out DIR] [--set key=value ...]
    jcmps report accuracy|stability [--quick] --out DIR

SCENE is a built-in scene name or a TOML file (default: ``dam_break``). User errors (unknown scene, unknown or
mistyped key, non-physical value, too large a time step) print one line ``jcmps: error: ...`` and exit with
status 2; a run stopped for a numerical reason exits with status 3 and keeps its output up to the last good chunk.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DEFAULT_SCENE = "dam_break"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="jcmps", description="Differentiable multiphase MPS solver for water slamming")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scene")
    r.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="built-in scene name or TOML file")
    r.add_argument("--out", default=None, help="HDF5 output file (default: SCENE.h5)")
    r.add_argument("--plot", default=None, help="PNG of the probe pressures (default: next to --out)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter: l0=0.005, scheme.ecs=false, run.t_end=0.5")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--resume", default=None, metavar="FILE.h5",
                   help="continue a killed run from the last snapshot in FILE.h5 (its own configuration)")
    sub.add_parser("scenes", help="list the built-in scenes and their parameters")
    v = sub.add_parser("validate", help="run a validation case")
    v.add_argument("case", help="hydrostatic, dambreak_ko, dambreak_lobovsky, piston, gas_column")
    v.add_argument("--json", action="store_true", help="print one JSON object")
    v.add_argument("--out", default=None, help="folder for the comparison PNGs")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    rp = sub.add_parser("report", help="work-precision (accuracy) or stability report: CSV, JSON and PNGs")
    rp.add_argument("which", choices=("accuracy", "stability"))
    rp.add_argument("--quick", action="store_true", help="the short version (CI runs it)")
    rp.add_argument("--out", required=True, help="output folder")
    rp.add_argument("--peers", default=None, help="peer figures folder (default: ../shared/peers beside the data)")
    return ap


def _cmd_run(args) -> int:
    from . import plotting
    from .simulation import Simulation, load_config

    if args.resume:
        from .simulation import resume

        result = resume(args.resume, progress=False if args.no_progress else None)
        plot = Path(args.plot) if args.plot else Path(args.resume).with_suffix(".png")
        plotting.probe_history(result, plot)
        print(json.dumps({**result.summary(), "resumed": True, "plot": str(plot)}))
        return 0
    cfg = load_config(args.scene, args.overrides)
    out = Path(args.out) if args.out else Path(f"{cfg.scene}.h5")
    sim = Simulation(cfg)
    lim = sim.limits()
    print(f"jcmps: {cfg.scene}: {sim.n_fluid} fluid of {sim.n_particles} particles, l0 = {sim.setup.l0:g} m, "
          f"dt = {lim['dt']:.3g} s (Courant {lim['courant']:.3g}, viscous {lim['viscous']:.2g}), "
          f"t_end = {cfg.run.t_end:g} s", file=sys.stderr)
    result = sim.run(out=out, progress=False if args.no_progress else None)
    plot = Path(args.plot) if args.plot else out.with_suffix(".png")
    plotting.probe_history(result, plot)
    summary = result.summary()
    summary["plot"] = str(plot)
    print(json.dumps(summary))
    return 0


def _cmd_scenes(args) -> int:
    from .scenes import REGISTRY

    for name, spec in sorted(REGISTRY.items()):
        print(f"{name}: {spec.description}")
        for pname, default, help_ in spec.parameters():
            print(f"    {pname} = {default!r}    # {help_}")
        print(f"    [run] t_end = {spec.run.t_end}, courant = {spec.run.courant}")
    return 0


def _cmd_validate(args) -> int:
    from .validate import run_case

    res = run_case(args.case, args.overrides, args.out)
    if args.json:
        print(json.dumps(res))
    else:
        status = "PASS" if res["passed"] else "FAIL"
        print(f"{res['case']}: {status}  {res['metric']} = {res['value']:.4g} (tolerance {res['tolerance']:g}), "
              f"{res['n_particles']} particles, {res['wall_s']} s")
        for k, v in res.items():
            if k not in ("case", "metric", "value", "tolerance", "passed", "wall_s", "n_particles"):
                print(f"    {k}: {v}")
    return 0 if res["passed"] else 1


def _cmd_report(args) -> int:
    from . import report

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    if args.which == "accuracy":
        rows = report.accuracy(quick=args.quick, out=args.out, peers=args.peers, log=log)
        bad = [r for r in rows if r["status"] != "ok"]
        print(json.dumps({"report": "accuracy", "rows": len(rows), "stopped": len(bad), "out": args.out}))
    else:
        rows = report.stability(quick=args.quick, out=args.out, log=log)
        counts = {k: sum(r["outcome"] == k for r in rows) for k in ("completed", "stopped", "refused", "crashed")}
        print(json.dumps({"report": "stability", "rows": len(rows), **counts, "out": args.out}))
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .config import ConfigError
    from .data import DataMissing
    from .simulation import SimulationError

    try:
        return {"run": _cmd_run, "scenes": _cmd_scenes, "validate": _cmd_validate,
                "report": _cmd_report}[args.command](args)
    except ConfigError as e:
        print(f"jcmps: error: {e}", file=sys.stderr)
        return 2
    except DataMissing as e:
        print(f"jcmps: error: {e}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"jcmps: run stopped: {e.args[0]}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
