"""Run a scene (a TOML file of examples/ or a built-in name) and draw it: particles at a chosen snapshot, and the
probe histories; a run that stops (SimulationError) is drawn at its last good state, with its message.

    python examples/picture.py SCENE.toml --out PNG [--field p|phase|speed] [--at last|peak:PROBE|TIME]
                               [--set key=value ...] [--h5 FILE.h5] [--lobovsky SENSOR] [--title TEXT]

Writes PNG (particles), PNG's stem + "_probes.png" (the probe pressures) and, with --lobovsky, stem + "_SENSOR.png"
(the sensor against Lobovsky et al. 2014 with the measured band); the run file goes to --h5 (default: PNG's stem
+ ".h5" in the current folder). Prints one JSON line. Examples (the README gallery):

    python examples/picture.py examples/dam_break_lobovsky.toml --set run.output_interval=0.005 \\
        --at peak:sensor1 --lobovsky sensor2 --out docs/gallery/dam_break_impact.png
    python examples/picture.py examples/plate_drop_void.toml --at peak:plate_0 --out docs/gallery/plate_void.png
    python examples/picture.py examples/plate_drop_air.toml --field phase --out docs/gallery/plate_air.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import h5py
import numpy as np

import jcmps
from jcmps import plotting
from jcmps.simulation import Simulation, SimulationError, load_config


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", help="TOML file or built-in scene name")
    ap.add_argument("--out", required=True, help="PNG of the particles")
    ap.add_argument("--field", default="p", help="p, phase or speed (default p)")
    ap.add_argument("--at", default="last", help="last (default), peak:PROBE (snapshot nearest that probe's peak) "
                                                 "or a time in s (nearest snapshot)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--h5", default=None, help="run file (default: PNG stem + .h5 in the current folder)")
    ap.add_argument("--lobovsky", default=None, metavar="SENSOR", help="also draw SENSOR against Lobovsky 2014")
    ap.add_argument("--title", default=None)
    args = ap.parse_args(argv)
    plotting.check_field(args.field)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    h5 = Path(args.h5) if args.h5 else Path(out.stem + ".h5")
    sim = Simulation(load_config(args.scene, args.overrides + ["run.progress=false"]))
    print(f"{sim.config.scene}: {sim.n_particles} particles, dt = {sim.dt:.3g} s", file=sys.stderr)
    stop = None
    try:
        res = sim.run(out=h5)
    except SimulationError as err:  # keep what ran: the records up to the last good step
        res, stop = err.result, str(err)
        print(f"run stopped: {stop}", file=sys.stderr)
    with h5py.File(h5, "r") as f:
        snap_t = f["snapshots/time"][()]
    if args.at == "last":
        k, t_pick = None, float(res.state.time)
    else:
        if args.at.startswith("peak:"):
            t, p = res.probe(args.at.split(":", 1)[1])
            t_pick = float(t[int(np.argmax(p))])
        else:
            t_pick = float(args.at)
        k = int(np.argmin(np.abs(snap_t - t_pick)))
    title = args.title
    if title is None:
        when = float(res.state.time) if k is None else float(snap_t[k])
        title = f"{sim.config.scene}, l0 = {sim.setup.l0 * 1e3:g} mm: t = {when * 1e3:.2f} ms"
        if k is not None and args.at.startswith("peak:"):
            title += f" (peak of {args.at[5:]} at {t_pick * 1e3:.2f} ms)"
        if stop:
            title += f"\nstopped at {stop.split(':', 1)[0]}, last good state shown"
    if k is None:  # the final (or last good) state of the run
        plotting.snapshot(res, out, field=args.field, title=title)
    else:
        plotting.snapshot(h5, out, field=args.field, index=k, title=title)
    probes = out.with_name(out.stem + "_probes.png")
    probe_title = f"{sim.config.scene}, l0 = {sim.setup.l0 * 1e3:g} mm: probe pressures"
    if stop:
        where, why = stop.split(":", 1)
        probe_title += f"\nrun stopped at {where} ({why.split(',')[0].strip()})"
    plotting.probe_history(res, probes, title=probe_title)
    written = [str(out), str(probes)]
    if args.lobovsky:
        written.append(str(plotting.lobovsky(res, out.with_name(f"{out.stem}_{args.lobovsky}.png"), args.lobovsky)))
    print(json.dumps({"scene": sim.config.scene, "status": res.status, "stopped": stop, "steps": len(res.records.time),
                      "snapshot": k, "time": t_pick, "wrote": written, "run_file": str(h5),
                      "peaks_pa": res.summary()["probe_peaks_pa"]}))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except jcmps.ConfigError as e:
        print(f"picture.py: error: {e}", file=sys.stderr)
        sys.exit(2)
