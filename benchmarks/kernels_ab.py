"""Whole-step cost of this checkout's jcmps against an earlier revision, in one process on one saved state.

Usage::

    python3 benchmarks/kernels_ab.py --base 63c2fad [--sizes 16000,32000] [--steps 3] [--repeats 3] [--one-thread]
    python3 benchmarks/kernels_ab.py --base 63c2fad --case peer --sizes 0.01,0.005 [--peer-t0 0.3] ...

The package at ``--base`` is extracted with ``git archive`` into a temporary folder and imported as ``jcmps_base``
(jcmps imports itself relatively, so the renamed copy is self-contained). For each size the Lobovsky dam break of
``benchmarks/step.py`` (same resolution rule) is spun up with this checkout for ``--spinup-steps`` steps at Courant
0.2 (with ``--case peer``: the compiled peer's own dam break, ``benchmarks/peer_case.py``, at each spacing of
``--sizes``, run to ``--peer-t0`` at its Δt); from that state both packages build their own ``Simulation`` (so
each uses its own default neighbour capacities, grown on the saved state by the package's chunk driver,
``jcmps.driver.run_fitted_chunk``, where it has one), compile ``run_chunk`` for ``--steps`` steps at the scene's Courant number, and run it ``--repeats``
times, interleaved. One JSON line per size: ``base_cpu_ms`` / ``new_cpu_ms`` (process CPU time per step, best of the
repeats: less sensitive than wall time to other jobs on shared cores; with ``--one-thread`` XLA runs single-threaded
so that CPU time is the work done), ``*_wall_ms``, ``cpu_ratio`` and ``wall_ratio`` (new / base), the capacities
``*_grid`` ([cell_capacity, max_neighbors]), ``*_compile_s``, mean CG iterations, ``p_max_rel_diff`` (final
pressure fields, relative to the largest pressure) and ``pos_max_diff_m``. With ``--split``, also the per-phase
CPU times [ms] of one step on the saved state, ``*_split_ms`` = {neighbors, operators, solve}, cut as
``benchmarks/step.py`` cuts them (prefixes of each package's own ``step`` through its timing hook, median of
repeated calls; both revisions need the hook). No timed assertions.
"""

from __future__ import annotations

import argparse
import json
import statistics
import os
import subprocess
import sys
import tempfile
import time

if "--one-thread" in sys.argv:
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
# this checkout's package, not whichever jcmps is installed (an editable install may point at another checkout)
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)
import step as bench  # noqa: E402  (benchmarks/step.py: resolution rule and spin-up)
from peer_case import peer_overrides  # noqa: E402


def extract(rev: str, into: str) -> None:
    """``git archive rev jcmps`` into ``into/jcmps_base``."""
    root = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=HERE, capture_output=True, text=True,
                          check=True).stdout.strip()
    tar = subprocess.run(["git", "archive", rev, "jcmps"], cwd=root, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", into], input=tar, check=True)
    os.rename(os.path.join(into, "jcmps"), os.path.join(into, "jcmps_base"))


def package_run(pkg, overrides: list[str], state_np, phys_np, steps: int):
    """(chunk function, state, physics, model, compile seconds) of package ``pkg`` on the saved state."""
    sim_mod, particles, step_mod = pkg.simulation, pkg.particles, pkg.integrate
    cfg = sim_mod.load_config(bench.SCENE, overrides)
    sim = sim_mod.Simulation(cfg)
    state = particles.State(*[None if x is None else jnp.asarray(x) for x in state_np])
    phys = type(sim.physics)(*[None if x is None else jnp.asarray(x) for x in phys_np])
    model = sim.model

    def compile_for(m) -> float:
        t0 = time.perf_counter()
        step_mod.run_chunk.lower(state, phys, m, steps).compile()
        return time.perf_counter() - t0

    compile_s = [compile_for(model)]
    driver = getattr(pkg, "driver", None)
    if driver is not None:  # a warm-up chunk grows the capacities (the package's own loop) until none overflows
        _, _, model = driver.run_fitted_chunk(state, phys, model, steps,
                                              on_grow=lambda m: compile_s.append(compile_for(m)))
    return (lambda: step_mod.run_chunk(state, phys, model, steps)), model, sum(compile_s)


def cpu_ms(fn, *args, repeats: int = 7) -> float:
    """Median process CPU time [ms] of ``fn(*args)`` after one untimed (compiling) call."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        c = time.process_time()
        jax.block_until_ready(fn(*args))
        times.append(1e3 * (time.process_time() - c))
    return statistics.median(times)


def phase_split(pkg, state, phys, model) -> dict:
    """CPU ms of the neighbour build, the operators (the rest of ``step``) and the PPE solve of one step, cut as
    ``benchmarks/step.py`` cuts them: prefixes of the package's own ``step`` through its timing hook, differenced.
    A revision from before the hook (no ``jcmps.step.PHASES``) cannot be split."""
    if not hasattr(pkg.step, "PHASES"):
        raise SystemExit(f"--split: {pkg.__name__} has no phase hook (jcmps.step.PHASES); pick a later --base")
    t = {mark: cpu_ms(bench.step_prefix(model, mark, pkg), state, phys)
         for mark in ("predict", "neighbours", "source", "ppe_solve", None)}
    neighbours, solve = t["neighbours"] - t["predict"], t["ppe_solve"] - t["source"]
    return {"neighbors": neighbours, "operators": t[None] - neighbours - solve, "solve": solve}


def spun_up_state(size, args, pkg) -> tuple[list[str], object, object, float]:
    """(overrides, state, physics, l0) of the measured state: Lobovsky's dam break spun up as ``benchmarks/step.py``
    does (``--case lobovsky``, ``size`` particles), or the peer's dam break (``--case peer``, l0 = ``size``
    metres) run with this checkout (``pkg``) to ``--peer-t0`` at its own Δt."""
    if args.case == "peer":
        overrides = peer_overrides(size, args.peer_t0)
        sim = pkg.simulation.Simulation(pkg.simulation.load_config(bench.SCENE, overrides))
        sim.run()
        return overrides, jax.device_get(sim.state), jax.device_get(sim.physics), size
    k = bench.choose_k(int(size))
    sim = bench.spin_up(k, 0.15, args.spinup_steps, 0.2)
    phys, _, _ = bench.measurement_physics(sim)
    l0 = bench.BASE_L0 / k
    return [f"l0={l0!r}", "run.progress=false"], jax.device_get(sim.state), jax.device_get(phys), l0


def ab_size(size, args, base_pkg, new_pkg) -> dict:
    overrides, state_np, phys_np, l0 = spun_up_state(size, args, new_pkg)
    out = {}
    for name, pkg in (("base", base_pkg), ("new", new_pkg)):
        run, model, compile_s = package_run(pkg, overrides, state_np, phys_np, args.steps)
        final, rec = jax.device_get(run())
        if np.any(rec.cell_overflow) or np.any(rec.list_overflow):
            raise RuntimeError(f"{name}: neighbour capacity overflow in the measured chunk")
        out[name] = dict(run=run, grid=[model.grid.cell_capacity, model.grid.max_neighbors], compile_s=compile_s,
                         p=np.asarray(final.p), pos=np.asarray(final.pos), iters=float(np.mean(rec.cg_iters)),
                         cpu=[], wall=[])
        if args.split:
            state = pkg.particles.State(*[jnp.asarray(x) for x in state_np])
            phys_pkg = pkg.particles.Physics(*[jnp.asarray(x) for x in phys_np])
            out[name]["split"] = phase_split(pkg, state, phys_pkg, model)
    for _ in range(args.repeats):
        for o in out.values():
            c, w = time.process_time(), time.perf_counter()
            jax.block_until_ready(o["run"]())
            o["cpu"].append(1e3 * (time.process_time() - c) / args.steps)
            o["wall"].append(1e3 * (time.perf_counter() - w) / args.steps)
    b, n = out["base"], out["new"]
    res = {"case": args.case, "requested_size": size, "l0": l0,
           "n_particles": int(np.sum(np.asarray(state_np.kind) != bench.INACTIVE)), "steps": args.steps, "t_start": float(state_np.time), "base": args.base, "one_thread": args.one_thread}
    for name, o in out.items():
        res.update({f"{name}_cpu_ms": min(o["cpu"]), f"{name}_wall_ms": min(o["wall"]), f"{name}_grid": o["grid"],
                    f"{name}_compile_s": o["compile_s"], f"{name}_cg_iters_mean": o["iters"]})
        if "split" in o:
            res[f"{name}_split_ms"] = o["split"]
    res["new_package"] = os.path.dirname(new_pkg.__file__)
    res["cpu_ratio"] = min(n["cpu"]) / min(b["cpu"])
    res["wall_ratio"] = min(n["wall"]) / min(b["wall"])
    res["p_max_rel_diff"] = float(np.max(np.abs(n["p"] - b["p"])) / max(np.max(np.abs(b["p"])), 1e-300))
    res["pos_max_diff_m"] = float(np.max(np.abs(n["pos"] - b["pos"])))
    return res


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True, help="git revision to compare against")
    parser.add_argument("--case", choices=("lobovsky", "peer"), default="lobovsky",
                        help="Lobovsky's dam break (benchmarks/step.py) or the compiled peer's (benchmarks/peer_case.py)")
    parser.add_argument("--sizes", default="16000,32000",
                        help="comma-separated target particle counts (--case peer: spacings l0 in metres)")
    parser.add_argument("--peer-t0", type=float, default=0.3, help="--case peer: the measured state's time [s]")
    parser.add_argument("--steps", type=int, default=3, help="steps per timed chunk")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved timed chunks per package (best kept)")
    parser.add_argument("--spinup-steps", type=int, default=60, help="spin-up steps (Courant 0.2)")
    parser.add_argument("--one-thread", action="store_true", help="single-threaded XLA (CPU time = work)")
    parser.add_argument("--split", action="store_true", help="also time the phases of one step (CPU ms)")
    args = parser.parse_args(argv)
    import jcmps

    with tempfile.TemporaryDirectory() as tmp:
        extract(args.base, tmp)
        sys.path.insert(0, tmp)
        import jcmps_base
        import jcmps_base.simulation  # noqa: F401
        import jcmps.simulation  # noqa: F401

        for size in [float(s) if args.case == "peer" else int(s) for s in args.sizes.split(",") if s.strip()]:
            res = ab_size(size, args, jcmps_base, jcmps)
            print(json.dumps(bench.rounded(res)), flush=True)


if __name__ == "__main__":
    main()
