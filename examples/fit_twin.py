"""Fit the gas sound speed of the liquid piston to a noisy synthetic pressure history (a "twin" experiment).

    python examples/fit_twin.py [--steps 50] [--out twin_fit.png]

The "measurement" is jcmps's own gas pressure (probe gas_mid, l0 = 1 cm, 60 steps) at Cs_gas = 340 m/s plus
Gaussian noise of 5 % of its RMS (σ = that noise); the fit starts at 442 m/s (+30 %) and runs Adam on the
reparameterised Cs_gas in (100, 1000) m/s. Writes the PNG (measurement, initial and fitted histories, loss) and the
fit history as HDF5 beside it; prints the summary as one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from jcmps.calibrate import FreeParameter, Measurement, fit
from jcmps.differentiable import Rollout
from jcmps.simulation import Simulation, load_config


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=50, help="optimiser steps (default 50)")
    ap.add_argument("--out", default="twin_fit.png")
    args = ap.parse_args(argv)
    ro = Rollout(Simulation(load_config("piston", ["l0=0.01", "run.progress=false"])), 60, ["cs_gas"])
    truth = ro.forward({"cs_gas": 340.0})
    t, p = np.asarray(truth.time), np.asarray(truth.probes[:, 0])
    noise = 0.05 * np.sqrt(np.mean(p**2))
    rng = np.random.default_rng(0)
    meas = Measurement(t, p + noise * rng.standard_normal(len(t)), np.full(len(t), noise),
                       "synthetic measurement (Cs_gas = 340 m/s, 5 % noise)")
    res = fit(ro, "gas_mid", meas, [FreeParameter("cs_gas", 100.0, 1000.0)], start={"cs_gas": 442.0},
              steps=args.steps, learning_rate=0.1, progress=False)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    res.plot(out, title=f"piston twin: Cs_gas {res.initial['cs_gas']:.0f} -> {res.final['cs_gas']:.1f} m/s "
                        f"(truth 340) in {args.steps} steps")
    res.save(out.with_suffix(".h5"))
    print(json.dumps({**res.summary(), "plot": str(out)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
