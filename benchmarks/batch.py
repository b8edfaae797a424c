"""Throughput of batch runs (``jcmps.batch``) against the same members run one by one.

Usage::

    python3 benchmarks/batch.py [--batches 1,4,16] [--devices 1,2] [--steps 40] [--l0 0.01] [--repeats 3]

Prints one JSON object per line on stdout (progress on stderr), one line per (devices, batch). The scene is the
liquid piston on a gas layer (``piston``, l0 = 0.01 m: 287 particles, 75 of them fluid), ``--steps`` steps of the
scene's Δt; the members sweep the gas sound speed over [250, 400] m/s and the impact speed over [0.005, 0.05]
m/s (all stable). For each device count a child process is started with
``XLA_FLAGS=--xla_force_host_platform_device_count=D`` (the flag must be set before jax is imported).

Fields:

* ``batch``, ``devices``, ``particles``, ``steps``;
* ``members_per_s``: members / wall time of ``batch.run_sweep`` (no output files), compiled beforehand by an
  identical first run whose extra time is ``compile_s``; best of ``--repeats``;
* ``sequential_members_per_s``: members / wall time of ``batch.run_sequential`` (each member through
  ``Simulation.run``, compiled beforehand); best of ``--repeats``; it runs on one device whatever ``devices`` is;
* ``speedup`` = members_per_s / sequential_members_per_s;
* ``compile_s``, ``sequential_compile_s``: the first pass's extra wall time (JIT compile) of the batch and of the
  one-by-one runs (these share one compiled chunk: same model, same chunk length); a separate ``jcmps run``
  process per member would pay the latter once per member;
* ``batch_wall_s``, ``sequential_wall_s`` and ``batch_cpu_s``, ``sequential_cpu_s``: the best wall and process
  CPU times (all threads) of the interleaved repeats: on a loaded machine the CPU time is the steadier measure of
  the work done, the wall time shows what parallelism over the devices buys;
* ``cg_iters_mean`` and ``cg_iters_max_over_members``: the mean over members of their mean CG iterations per step,
  and the mean over steps of the largest count among the members (a batched CG runs until its slowest member
  converges, so the batch does the second);
* ``load_1min``: the 1-minute load average when the line was measured (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def child(args) -> None:
    sys.path.insert(0, str(ROOT))
    import numpy as np

    import jcmps  # noqa: F401
    from jcmps import batch

    base = {"scene": "piston", "params": {"l0": args.l0, "v0": 0.005}, "run": {"progress": False}}
    sim = batch.build_member(batch.Sweep(base, [batch.Member(0, {})]), batch.Member(0, {}))
    base["run"]["t_end"] = args.steps * sim.dt * (1 - 1e-9)
    for b in args.batches:
        cs = np.linspace(250.0, 400.0, b) if b > 1 else np.array([340.0])
        speed = np.linspace(0.005, 0.05, b)[::-1] if b > 1 else np.array([0.05])
        members = [batch.Member(k, {"cs_gas": float(c), "initial_speed": float(v)})
                   for k, (c, v) in enumerate(zip(cs, speed))]
        sweep = batch.Sweep(base, members)
        t0 = time.perf_counter()
        first = batch.run_sweep(sweep)
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        batch.run_sequential(sweep)  # compile
        t_first_seq = time.perf_counter() - t0
        best = seq = cpu = seq_cpu = float("inf")
        for _ in range(args.repeats):  # interleaved, so that both see the same load on a shared machine
            t0, c0 = time.perf_counter(), time.process_time()
            res = batch.run_sweep(sweep)
            best, cpu = min(best, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
            t0, c0 = time.perf_counter(), time.process_time()
            ref = batch.run_sequential(sweep)
            seq, seq_cpu = min(seq, time.perf_counter() - t0), min(seq_cpu, time.process_time() - c0)
        assert all(r.status == "complete" for r in res.results), [r.message for r in res.results]
        iters = np.stack([r.records.cg_iters for r in res.results])
        line = {"batch": b, "devices": res.devices, "particles": sim.n_particles, "steps": args.steps,
                "members_per_s": round(b / best, 3), "sequential_members_per_s": round(b / seq, 3),
                "speedup": round(seq / best, 3), "batch_wall_s": round(best, 3), "sequential_wall_s": round(seq, 3),
                "batch_cpu_s": round(cpu, 3), "sequential_cpu_s": round(seq_cpu, 3),
                "compile_s": round(max(0.0, t_first - best), 2), "compilations": first.compilations,
                "sequential_compile_s": round(max(0.0, t_first_seq - seq), 2),
                "cg_iters_mean": round(float(iters.mean()), 1),
                "cg_iters_max_over_members": round(float(iters.max(axis=0).mean()), 1),
                "load_1min": round(os.getloadavg()[0], 2)}
        assert all(np.array_equal(r.records.cg_iters, q.records.cg_iters) for r, q in zip(res.results, ref.results))
        print(json.dumps(line), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", default="1,4,16")
    ap.add_argument("--devices", default="1,2")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--l0", type=float, default=0.01)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.batches = [int(x) for x in str(args.batches).split(",")]
    if args.child:
        child(args)
        return
    for d in (int(x) for x in args.devices.split(",")):
        print(f"batch benchmark: {d} device(s)", file=sys.stderr, flush=True)
        env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={d}"}
        cmd = [sys.executable, __file__, "--child", "--batches", ",".join(map(str, args.batches)),
               "--steps", str(args.steps), "--l0", str(args.l0), "--repeats", str(args.repeats)]
        subprocess.run(cmd, env=env, check=True)


if __name__ == "__main__":
    main()
