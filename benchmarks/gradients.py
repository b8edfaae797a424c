"""Cost and accuracy of gradients through rollouts: one JSON line per (scene, steps, checkpointing).

Each measurement runs in its own subprocess, so ``peak_rss_mb`` (the process's peak resident memory, from
``resource.getrusage``) belongs to that rollout alone. Fields:

* ``scene``, ``steps``, ``param``, ``checkpoint`` (chunk length L, 0 = none), ``n_particles``;
* ``rel_error``: |autodiff − central FD| / |FD| of d loss/d param (FD step ``--fd-step``, default 1e-4 relative;
  PPE tol 1e-12); ``fd_consistency``: |FD(h) − FD(h/4)| / |FD(h)|, large when a free-surface flag, band membership or
  neighbour flips inside ±h (then the FD, not the gradient, is what is off);
* ``fwd_s``: the compiled forward rollout; ``value_and_grad_s``: the compiled value and gradient (each the best of
  3 interleaved repetitions); ``ratio``;
* ``compile_s``: compiling both; ``peak_rss_mb``.

The loss is the mean square of the scene's first probe (the piston's gas pressure), divided by 1e4 Pa².

    python benchmarks/gradients.py                 # piston, l0 = 5 mm, 100 and 1000 steps, with/without checkpoints
    python benchmarks/gradients.py --steps 100 --l0 0.01 --checkpoint 0 10
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time


def measure(scene: str, l0: float, steps: int, param: str, checkpoint: int, overrides: list[str],
            fd_step: float = 1e-4, reps: int = 3) -> dict:
    import jax
    import jax.numpy as jnp

    from jcmps.differentiable import Rollout, fd_check
    from jcmps.simulation import Simulation, load_config

    sim = Simulation(load_config(scene, [f"l0={l0}", "solver.tol=1e-12", "run.progress=false"] + overrides))
    ro = Rollout(sim, steps, [param], checkpoint=checkpoint)
    vals = ro.base_values()

    def loss(o):
        return jnp.mean(o.probes[:, 0] ** 2) / 1e4

    t0 = time.perf_counter()
    ro.forward(vals)
    ro.value_and_grad(loss, vals)
    compile_s = time.perf_counter() - t0
    fwd = vg = math.inf
    for _ in range(reps):  # interleaved, best of ``reps``: the machine is shared, the minimum is the least disturbed
        t0 = time.perf_counter()
        jax.block_until_ready(ro.forward(vals).probes)
        fwd = min(fwd, time.perf_counter() - t0)
        t0 = time.perf_counter()
        ro.value_and_grad(loss, vals)
        vg = min(vg, time.perf_counter() - t0)
    fd = fd_check(ro, loss, vals, param, rel_step=fd_step)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"scene": scene, "l0": l0, "steps": steps, "param": param, "checkpoint": ro.checkpoint,
            "n_particles": sim.n_particles, "rel_error": fd["rel_error"], "fd_consistency": fd["fd_consistency"],
            "grad": fd["grad"], "fd_step": fd_step, "fwd_s": round(fwd, 4), "value_and_grad_s": round(vg, 4), "ratio": round(vg / fwd, 3),
            "compile_s": round(compile_s, 2), "peak_rss_mb": round(rss, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="piston")
    ap.add_argument("--l0", type=float, default=0.005)
    ap.add_argument("--param", default="cs_gas")
    ap.add_argument("--steps", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--checkpoint", type=int, nargs="+", default=[0, -1],
                    help="chunk lengths; 0 = no checkpointing, -1 = the default round(sqrt(steps))")
    ap.add_argument("--fd-step", type=float, default=1e-4, help="relative finite-difference step")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        ck = args.checkpoint[0]
        print(json.dumps(measure(args.scene, args.l0, args.steps[0], args.param, None if ck < 0 else ck,
                                 args.overrides, args.fd_step)))
        return 0
    for steps in args.steps:
        for ck in args.checkpoint:
            cmd = [sys.executable, __file__, "--one", "--scene", args.scene, "--l0", str(args.l0), "--param",
                   args.param, "--steps", str(steps), "--checkpoint", str(ck), "--fd-step", str(args.fd_step)]
            for o in args.overrides:
                cmd += ["--set", o]
            r = subprocess.run(cmd, capture_output=True, text=True)
            line = r.stdout.strip().splitlines()[-1] if r.returncode == 0 and r.stdout.strip() else None
            if line:
                print(line, flush=True)
            else:
                err = (r.stderr.strip().splitlines() or ["?"])[-1]
                print(json.dumps({"scene": args.scene, "steps": steps, "checkpoint": ck, "error": err[:300],
                                  "returncode": r.returncode}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
