"""Time step cost of the semi-implicit MPS solver on the Lobovsky dam break.

Usage::

    python3 benchmarks/step.py [--sizes 4000,16000,64000] [--steps N] [--repeats R] [--quick] [--set key=value ...]

``--set`` applies configuration overrides to every dam-break run of the benchmark (for example
``--set scheme.surface_blend=false`` to time the step without a part of the scheme); compare two such runs as a
ratio on the same, otherwise idle machine.

Prints one JSON object per line on stdout, one line per requested size (progress goes to stderr). For each size:

1. **Resolution.** The dam break (column 0.6 m x 0.3 m, tank 1.61 m x 0.6 m) is built at l0 = 0.01/k m, the
   only spacings that divide every length of the geometry; k is chosen so that the number of active particles
   (fluid, wall and dummy) is closest to the requested size.
2. **Spin-up.** The scene is advanced through ``Simulation.run`` (which grows the neighbour capacities on
   overflow) for ``--spinup-time`` seconds at ``--spinup-courant``, capped at ``--spinup-steps`` steps, so the
   measured state carries a pressure field and a moving front instead of the initial lattice. The time reached
   is ``t_start``.
3. **Chunk timing.** ``run_chunk`` is compiled ahead of time (``compile_s``), run once as a warm-up chunk, then a
   second chunk from the same state is timed with ``jax.block_until_ready``: ``ms_per_step`` is its mean. The
   measured steps use the scene's own Courant number (0.1), not the spin-up one.
4. **Tolerance, preconditioner and warm start.** The timed chunk runs the solver as configured: the multigrid
   preconditioner and ``solver.density_tol`` (default 1e-6; ``--density-tol`` sets it), the stop once the residual,
   as a one-step number-density error, is below it (``jcmps.ppe.tolerance``). The same chunk is run again from the
   same state with ``density_tol = 0`` (the relative tolerance ``tol`` = 1e-8 alone: ``ms_per_step_strict``,
   ``cg_iters_strict_mean``), without preconditioner at that tolerance (``ms_per_step_plain``,
   ``cg_iters_plain_mean``), cold (``solver.warm_start = false``) without preconditioner (``cg_iters_cold_mean``,
   the issue's reference count) and cold with it (``cg_iters_cold_precond_mean``). ``iters_ratio`` =
   ``cg_iters_strict_mean`` / ``cg_iters_cold_mean`` compares equal tolerances; ``iters_ratio_default`` puts the
   configured chunk's ``cg_iters_mean`` over the same cold count. ``probe_max_rel_diff`` and ``p_max_rel_diff``
   (largest probe and final pressure difference over the largest value) compare the strict preconditioned chunk
   with the plain one (they agree within the solver tolerance); ``density_tol_probe_max_rel_diff`` and
   ``density_tol_p_max_rel_diff`` compare the configured chunk with the plain one. ``speedup_vs_plain`` and
   ``speedup_strict_vs_plain`` are ``ms_per_step_plain`` over ``ms_per_step`` and ``ms_per_step_strict``. The
   three timed chunks are interleaved ``--repeats`` times and the best of each kept.
5. **Split.** One step on the measured state is cut at its phase boundaries through the step's timing hook
   (``jcmps.step.step(..., upto=NAME)``): the prefixes of the step up to ``predict``, ``neighbours``, ``source``
   and ``ppe_solve`` and the whole step are compiled and timed (median of repeated calls), and differenced into
   (a) the neighbour build, (c) the PPE solve and (b) everything else (prediction, pair sums, viscosity, free
   surface, source, assembly, projection, stabilisation, bodies, advection and step records). The split is the
   package's own ``step``, not a copy of it.
6. **Bandwidth.** ``ppe.slot_matvec``, the product the solver applies (neighbour-slot-major arrays), on the
   measured system (best of repeated jitted calls; ``matvec_row_major_ms``: the row-major ``ppe.matvec``)
   against a STREAM-like triad a = b + s c on float64 arrays of ``--stream-mb`` MiB each, measured in the same
   run: ``matvec_gbs`` counts
   the bytes the product must move, 12 N K + 16 N (â_ij in float64, j as int32, y and the result),
   ``stream_gbs`` counts 3 arrays per triad, ``bandwidth_frac`` = their ratio. ``coef_fill`` is the fraction of the
   N K slots that hold a non-zero â_ij (the rest is list padding and dummy neighbours).
7. **Peer.** The MPS-Basic per-step time (2 threads, ``peers/mps_basic_summary.json``) at this particle count,
   interpolated log-log between its measured sizes (627 to 23865 particles) and extrapolated with the last
   segment's exponent beyond them (``peer_extrapolated``): ``peer_ms_per_step``, ``peer_ratio`` = peer / jcmps.
   The peer's dam break (1.0 m tank, 0.25 m × 0.5 m column) is not the same geometry as this one: equal particle
   count, not equal work. The peer solves its PPE to machine precision (relative residual 2e-16), jcmps to
   ``solver.density_tol`` (step 4).

After the sizes, one summary line: ``scaling_exponent`` (``scaling_exponent_strict``, ``_plain``), the least-squares slope of log ``ms_per_step``
(``ms_per_step_strict``, ``_plain``) against log ``n_particles`` over the sizes measured, and ``compile_s`` of the full two-phase step (``run_chunk`` of
``--two-phase-scene``, multiphase on, at its default resolution; ``--two-phase-scene none`` skips it).

Fields besides those named above: ``requested_size``; ``split_sum_ms`` and ``solve_frac`` (solve / split sum);
``split_cg_iters``, the iterations of the split's solve (the split is one step, ``ms_per_step`` a chunk mean);
``initial_residual_mean``, the warm start's relative residual before the first CG iteration (1 is no better than
starting from zero); ``converged`` and ``finite`` over the warm and cold chunks; the neighbour capacities
``grid``; ``bench_s``, the wall time of the whole size including spin-up.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

# this checkout's package, not whichever jcmps is installed
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import jcmps  # noqa: E402
from jcmps import ppe
from jcmps.particles import FLUID, INACTIVE
from jcmps.scenes import base as scene_base
from jcmps.simulation import Simulation, load_config
from jcmps.driver import run_fitted_chunk
from jcmps.integrate import run_chunk
from jcmps.model import Model

SCENE = "dam_break"
BASE_L0 = 0.01  # the largest spacing dividing 0.6, 0.3 and 1.61 m
DEFAULT_SIZES = (4000, 16000, 64000)
DEFAULT_STEPS = 20
QUICK_STEPS = 5
SPINUP_CHUNK = 50  # at most this many steps per spin-up chunk (an overflow redoes one chunk)


def log(message: str) -> None:
    """Progress line on stderr (stdout carries only the JSON lines)."""
    print(f"[bench] {message}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------------------------
# Resolution
# ---------------------------------------------------------------------------------------------------------------


EXTRA: list[str] = []  # the ``--set`` overrides, applied to every configuration


def scene_config(k: int, overrides: tuple[str, ...] = ()):
    """The dam-break configuration at l0 = BASE_L0 / k, with extra ``table.key=value`` overrides."""
    return load_config(SCENE, [f"l0={BASE_L0 / k!r}", "run.progress=false", *EXTRA, *overrides])


def particle_counts(k: int) -> tuple[int, int]:
    """(active particles, fluid particles) of the scene at l0 = BASE_L0 / k, from the geometry alone."""
    cfg = scene_config(k)
    kind = np.asarray(scene_base.get(SCENE).build(cfg.params).kind)
    return int(np.sum(kind != INACTIVE)), int(np.sum(kind == FLUID))


def choose_k(size: int) -> int:
    """The k whose total particle count is closest to ``size`` (counts grow like k²)."""
    best, best_err, k = 1, math.inf, 1
    while True:
        total, _ = particle_counts(k)
        if abs(total - size) < best_err:
            best, best_err = k, abs(total - size)
        if total >= size:
            return best
        k += 1


# ---------------------------------------------------------------------------------------------------------------
# Spin-up and chunk timing
# ---------------------------------------------------------------------------------------------------------------


def spin_up(k: int, t_target: float, max_steps: int, courant: float) -> Simulation:
    """A simulation advanced for min(t_target, max_steps Δt) at the given Courant number."""
    run_opts = (f"run.courant={courant!r}", "run.output_interval=0")
    n = max(1, min(max_steps, math.ceil(t_target / Simulation(scene_config(k, run_opts)).dt - 1e-9)))
    chunk = math.ceil(n / math.ceil(n / SPINUP_CHUNK))  # equal chunks of at most SPINUP_CHUNK steps
    sim = Simulation(scene_config(k, run_opts + (f"run.chunk_steps={chunk}",)))
    sim.run(t_end=n * sim.dt, progress=False)
    return sim


def measurement_physics(sim: Simulation):
    """The spun-up simulation's physics with Δt at the scene's default Courant number."""
    courant = scene_base.get(SCENE).run.courant
    dt = courant * sim.setup.l0 / sim.setup.u_ref
    return sim.physics._replace(dt=jnp.asarray(dt)), courant, dt


def compile_chunk(state, phys, model: Model, n: int) -> float:
    """Compile ``run_chunk`` ahead of time (it fills the jit cache); returns the seconds it took."""
    t0 = time.perf_counter()
    run_chunk.lower(state, phys, model, n).compile()
    return time.perf_counter() - t0


def warm_chunk(state, phys, model: Model, n: int) -> tuple[Model, float]:
    """Compile and run a warm-up chunk, growing capacities until no neighbour list overflows (the package's
    grow-and-redo loop, ``jcmps.driver.run_fitted_chunk``, compiling ahead of time after each growth).

    Returns the model that fits and the total compile time.
    """
    compile_s = [compile_chunk(state, phys, model, n)]

    def grew(m: Model) -> None:
        log(f"  neighbour capacity overflow: grown to {m.grid.cell_capacity} slots per three-cell run, "
            f"{m.grid.max_neighbors} neighbours")
        compile_s.append(compile_chunk(state, phys, m, n))

    _, _, model = run_fitted_chunk(state, phys, model, n, on_grow=grew)
    return model, sum(compile_s)


def timed_chunk(state, phys, model: Model, n: int):
    """Run one (already compiled) chunk; returns (seconds, step records as NumPy, final pressure)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(run_chunk(state, phys, model, n))
    seconds = time.perf_counter() - t0
    return seconds, jax.device_get(out[1]), np.asarray(out[0].p)


def cold_model(model: Model) -> Model:
    """``model`` with the PPE solve started from zero instead of the previous pressure."""
    return dataclasses.replace(model, solver=dataclasses.replace(model.solver, warm_start=False))


# ---------------------------------------------------------------------------------------------------------------
# Split of one step into neighbour build, operators and solve
# ---------------------------------------------------------------------------------------------------------------



def step_prefix(model: Model, upto: str | None, pkg=jcmps):
    """``pkg.step.step`` on (state, phys) at Δt = phys.dt, jitted, stopped after its phase ``upto`` through the
    step's timing hook (``jcmps.step``: ``step(..., upto=NAME)`` returns every quantity computed up to ``NAME``,
    so XLA cannot drop them); ``upto = None`` is the whole step."""
    return jax.jit(lambda state, phys: pkg.step.step(state, phys, model, phys.dt, upto=upto))


def phase_inputs(state, phys, model: Model, pkg=jcmps) -> dict:
    """The step's quantities up to its PPE solve on this state (positions r*, the list, the PPE system, ...)."""
    return step_prefix(model, "ppe_solve", pkg)(state, phys)


def median_ms(fn, *args, min_repeats: int = 3, max_repeats: int = 20, min_total_s: float = 1.0) -> float:
    """Median wall time [ms] of ``fn(*args)`` after one untimed (compiling) call."""
    jax.block_until_ready(fn(*args))
    times: list[float] = []
    while len(times) < min_repeats or (len(times) < max_repeats and sum(times) < min_total_s):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def split_step(state, phys, model: Model, pkg=jcmps) -> dict:
    """Per-phase times [ms] of one step on ``state`` and the CG iterations of its solve.

    Each prefix of the step up to a phase boundary is compiled through the step's hook and timed (median of
    repeated calls); a phase's time is the difference of the prefixes that end before and after it: the neighbour
    build (after ``predict`` up to ``neighbours``), the PPE solve (after ``source`` up to ``ppe_solve``) and the
    operators (the rest of the whole step)."""
    marks = ("predict", "neighbours", "source", "ppe_solve", None)
    t = {mark: median_ms(step_prefix(model, mark, pkg), state, phys) for mark in marks}
    neighbours = t["neighbours"] - t["predict"]
    solve = t["ppe_solve"] - t["source"]
    split = {"neighbors": neighbours, "operators": t[None] - neighbours - solve, "solve": solve}
    return {"split_ms": split, "split_cg_iters": int(phase_inputs(state, phys, model, pkg)["sol"].iters)}


def with_solver(model: Model, **changes) -> Model:
    """``model`` with solver options changed."""
    return dataclasses.replace(model, solver=dataclasses.replace(model.solver, **changes))


def best_seconds(fn, *args, repeats: int = 20) -> float:
    """Best wall time of ``fn(*args)`` over ``repeats`` calls after one untimed call."""
    jax.block_until_ready(fn(*args))
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def bandwidth(state, phys, model: Model, args) -> dict:
    """The PPE matvec's achieved bandwidth against a triad measured now (see the module docstring, item 6)."""
    ctx = phase_inputs(state, phys, model)
    system, j = ctx["system"], ctx["pairs"].j
    n, k = j.shape
    y = system.rhs
    coef_t, j_t = jax.block_until_ready(jax.jit(ppe.slot_major)(system, j))
    t_mv = best_seconds(jax.jit(ppe.slot_matvec), coef_t, j_t, y)
    t_rows = best_seconds(jax.jit(ppe.matvec), system, j, y)
    mv_bytes = 12 * n * k + 16 * n
    m = int(args.stream_mb * 2**20 // 8)
    b, c = jnp.ones(m), jnp.full(m, 2.0)
    triad = jax.jit(lambda b, c: b + 3.0 * c)
    t_tr = best_seconds(triad, b, c)
    mv_gbs, tr_gbs = mv_bytes / t_mv / 1e9, 3 * 8 * m / t_tr / 1e9
    return {"matvec_ms": 1e3 * t_mv, "matvec_row_major_ms": 1e3 * t_rows, "matvec_bytes": mv_bytes, "matvec_gbs": mv_gbs, "stream_gbs": tr_gbs,
            "bandwidth_frac": mv_gbs / tr_gbs, "coef_fill": float(jnp.mean(system.coef != 0)),
            "neighbor_width": k}


def peer_ms_per_step(n_particles: int, peers_dir: str) -> dict:
    """MPS-Basic's 2-thread ms per step at ``n_particles``, log-log interpolated (see item 7); {} without data."""
    path = os.path.join(peers_dir, "mps_basic_summary.json")
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        cases = json.load(f)["cases"]
    by_n = {}
    for c in cases:  # one figure per size: the full-length run (endTime >= 0.38 s), the fastest if several
        n = c["fluid"] + c["wall"] + c["dummy"]
        by_n[n] = min(by_n.get(n, math.inf), c["ms_per_step_2thr"])
    ns = np.array(sorted(by_n), float)
    ts = np.array([by_n[n] for n in sorted(by_n)], float)
    x = math.log(n_particles)
    lx, lt = np.log(ns), np.log(ts)
    if x <= lx[-1]:
        t = float(np.exp(np.interp(x, lx, lt)))
    else:
        slope = (lt[-1] - lt[-2]) / (lx[-1] - lx[-2])
        t = float(np.exp(lt[-1] + slope * (x - lx[-1])))
    return {"peer": "MPS-Basic 2 threads", "peer_ms_per_step": t, "peer_extrapolated": bool(x > lx[-1]),
            "peer_largest_n": int(ns[-1])}


def rel_diff(a, b) -> float:
    """max |a − b| / max |b| (0 when b is all zero, e.g. probes still dry)."""
    a, b = np.asarray(a), np.asarray(b)
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    return float(np.max(np.abs(a - b))) / scale if scale > 0 else 0.0


def two_phase_compile_s(scene: str) -> dict:
    """Compile time of ``run_chunk`` for a multiphase scene at its default resolution."""
    sim = Simulation(load_config(scene, ["run.progress=false"]))
    if not sim.model.scheme.multiphase:
        raise SystemExit(f"--two-phase-scene {scene} is not a multiphase scene")
    t0 = time.perf_counter()
    run_chunk.lower(sim.state, sim.physics, sim.model, sim.config.run.chunk_steps).compile()
    return {"two_phase_scene": scene, "n_particles": sim.n_particles, "compile_s": time.perf_counter() - t0,
            "chunk_steps": sim.config.run.chunk_steps, "preconditioner": sim.model.solver.preconditioner}


# ---------------------------------------------------------------------------------------------------------------
# One size
# ---------------------------------------------------------------------------------------------------------------


def bench_size(k: int, steps: int, args) -> dict:
    """All measurements at l0 = BASE_L0 / k; returns the JSON record (without the requested size)."""
    t0 = time.perf_counter()
    sim = spin_up(k, args.spinup_time, args.spinup_steps, args.spinup_courant)
    state, model = sim.state, sim.model
    log(f"  spin-up: {int(state.step)} steps to t = {float(state.time):.4f} s in {time.perf_counter() - t0:.1f} s")
    phys, courant, dt = measurement_physics(sim)

    if args.density_tol is not None:
        model = with_solver(model, density_tol=args.density_tol)
    model, compile_s = warm_chunk(state, phys, model, steps)
    strict = with_solver(model, density_tol=0.0)
    plain = with_solver(strict, preconditioner="none")
    for variant in (strict, plain):
        compile_chunk(state, phys, variant, steps)
        timed_chunk(state, phys, variant, steps)  # warm-up
    log(f"  compile {compile_s:.1f} s, warm-up chunks done")
    seconds, seconds_strict, seconds_plain = math.inf, math.inf, math.inf
    for _ in range(args.repeats):  # interleaved, best of each
        t, rec, p_pre = timed_chunk(state, phys, model, steps)
        seconds = min(seconds, t)
        t, rec_strict, p_strict = timed_chunk(state, phys, strict, steps)
        seconds_strict = min(seconds_strict, t)
        t, rec_plain, p_plain = timed_chunk(state, phys, plain, steps)
        seconds_plain = min(seconds_plain, t)
    log(f"  timed chunk: {1e3 * seconds / steps:.1f} ms/step, {np.mean(rec.cg_iters):.0f} CG iterations; "
        f"density_tol 0: {1e3 * seconds_strict / steps:.1f} ms/step, {np.mean(rec_strict.cg_iters):.0f}; "
        f"plain: {1e3 * seconds_plain / steps:.1f} ms/step, {np.mean(rec_plain.cg_iters):.0f}")
    _, rec_cold, _ = timed_chunk(state, phys, cold_model(plain), steps)
    _, rec_cold_pre, _ = timed_chunk(state, phys, cold_model(strict), steps)
    log(f"  cold chunks: {np.mean(rec_cold.cg_iters):.0f} CG iterations plain, "
        f"{np.mean(rec_cold_pre.cg_iters):.0f} preconditioned")
    split = split_step(state, phys, model)
    total = sum(split["split_ms"].values())
    log(f"  split: {', '.join(f'{n} {v:.1f}' for n, v in split['split_ms'].items())} ms")
    bw = bandwidth(state, phys, model, args)
    log(f"  matvec {bw['matvec_gbs']:.1f} GB/s, triad {bw['stream_gbs']:.1f} GB/s")

    strict_iters, cold_iters = float(np.mean(rec_strict.cg_iters)), float(np.mean(rec_cold.cg_iters))
    ms = 1e3 * seconds / steps
    peer = peer_ms_per_step(sim.n_particles, args.peers)
    return {
        "scene": SCENE,
        "n_particles": sim.n_particles,
        "n_fluid": sim.n_fluid,
        "l0": sim.setup.l0,
        "dt": dt,
        "courant": courant,
        "t_start": float(state.time),
        "spinup_steps": int(state.step),
        "spinup_courant": args.spinup_courant,
        "steps": steps,
        "preconditioner": model.solver.preconditioner,
        "tol": model.solver.tol,
        "density_tol": model.solver.density_tol,
        "ms_per_step": ms,
        "cg_iters_mean": float(np.mean(rec.cg_iters)),
        "ms_per_step_strict": 1e3 * seconds_strict / steps,
        "cg_iters_strict_mean": strict_iters,
        "ms_per_step_plain": 1e3 * seconds_plain / steps,
        "speedup_vs_plain": seconds_plain / seconds,
        "speedup_strict_vs_plain": seconds_plain / seconds_strict,
        "compile_s": compile_s,
        "cg_iters_plain_mean": float(np.mean(rec_plain.cg_iters)),
        "cg_iters_cold_mean": cold_iters,
        "cg_iters_cold_precond_mean": float(np.mean(rec_cold_pre.cg_iters)),
        "iters_ratio": strict_iters / cold_iters,
        "iters_ratio_default": float(np.mean(rec.cg_iters)) / cold_iters,
        "probe_max_rel_diff": rel_diff(rec_strict.probes, rec_plain.probes),
        "p_max_rel_diff": rel_diff(p_strict, p_plain),
        "density_tol_probe_max_rel_diff": rel_diff(rec.probes, rec_plain.probes),
        "density_tol_p_max_rel_diff": rel_diff(p_pre, p_plain),
        **bw,
        **peer,
        "peer_ratio": peer["peer_ms_per_step"] / ms if peer else None,
        "initial_residual_mean": float(np.mean(rec.initial_residual)),
        **split,
        "split_sum_ms": total,
        "solve_frac": split["split_ms"]["solve"] / total,
        "converged": bool(all(np.all(r.converged) for r in (rec, rec_strict, rec_plain, rec_cold, rec_cold_pre))),
        "finite": bool(all(np.all(r.finite) for r in (rec, rec_strict, rec_plain, rec_cold, rec_cold_pre))),
        "grid": {"cell_capacity": model.grid.cell_capacity, "max_neighbors": model.grid.max_neighbors},
        "device": jax.devices()[0].device_kind,
        "jax": jax.__version__,
        "jcmps": jcmps.__version__,
    }


def rounded(value):
    """Floats to 4 significant digits, recursively (keeps the JSON lines short)."""
    if isinstance(value, float):
        return float(f"{value:.4g}")
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [rounded(v) for v in value]
    return value


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)),
                        help="comma-separated target particle counts (fluid + wall + dummy)")
    parser.add_argument("--steps", type=int, default=None,
                        help=f"measured steps per chunk (default {DEFAULT_STEPS}, {QUICK_STEPS} with --quick)")
    parser.add_argument("--quick", action="store_true", help="smallest size only, few steps (smoke test)")
    parser.add_argument("--spinup-time", type=float, default=0.15, help="simulated spin-up time [s]")
    parser.add_argument("--spinup-steps", type=int, default=200, help="cap on the spin-up steps")
    parser.add_argument("--spinup-courant", type=float, default=0.2, help="Courant number of the spin-up")
    parser.add_argument("--repeats", type=int, default=2, help="interleaved timed chunks per variant (best kept)")
    parser.add_argument("--density-tol", type=float, default=None,
                        help="solver.density_tol of the measured chunks (default: the scene's, 1e-6; 0: off)")
    parser.add_argument("--stream-mb", type=float, default=256.0, help="MiB per array of the bandwidth triad")
    parser.add_argument("--peers", default=os.path.join(os.path.dirname(os.environ.get(
        "JCMPS_DATA", "/work/shared/data").rstrip("/")), "peers"), help="folder of the peer figures")
    parser.add_argument("--two-phase-scene", default="dam_break_air",
                        help="multiphase scene whose full step's compile time is reported (none: skip)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="configuration override for every dam-break run (repeatable)")
    args = parser.parse_args(argv)
    args.sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    if args.quick:
        args.sizes = [min(args.sizes)]
    return args


def steps_for(args) -> int:
    """Measured steps per chunk: ``--steps``, else a few with ``--quick``, else the default."""
    if args.steps is not None:
        return args.steps
    return QUICK_STEPS if args.quick else DEFAULT_STEPS


def main(argv=None) -> None:
    args = parse_args(argv)
    EXTRA[:] = args.set
    done: dict[int, dict] = {}
    for size in args.sizes:
        k = choose_k(size)
        if k not in done:
            n_particles, n_fluid = particle_counts(k)
            steps = steps_for(args)
            log(f"size {size}: l0 = {BASE_L0 / k:.6g} m, {n_particles} particles ({n_fluid} fluid), {steps} steps")
            t0 = time.perf_counter()
            done[k] = bench_size(k, steps, args)
            done[k]["bench_s"] = time.perf_counter() - t0
            log(f"  size {size} took {done[k]['bench_s']:.1f} s")
        print(json.dumps(rounded({"requested_size": size, "set": args.set, **done[k]})), flush=True)
    summary = {"summary": True, "sizes": [r["n_particles"] for r in done.values()],
               "ms_per_step": [r["ms_per_step"] for r in done.values()]}
    if len(done) >= 2:
        n = np.log([r["n_particles"] for r in done.values()])
        t = np.log([r["ms_per_step"] for r in done.values()])
        summary["scaling_exponent"] = float(np.polyfit(n, t, 1)[0])
        for variant in ("strict", "plain"):
            t_v = np.log([r[f"ms_per_step_{variant}"] for r in done.values()])
            summary[f"scaling_exponent_{variant}"] = float(np.polyfit(n, t_v, 1)[0])
    summary["peer_ratio"] = [r.get("peer_ratio") for r in done.values()]
    if args.two_phase_scene != "none":
        log(f"compiling the two-phase step of {args.two_phase_scene}")
        summary["two_phase"] = two_phase_compile_s(args.two_phase_scene)
        summary["compile_s"] = summary["two_phase"]["compile_s"]
    print(json.dumps(rounded(summary)), flush=True)


if __name__ == "__main__":
    main()
