"""The chunk driver: running compiled chunks of steps on the host, growing neighbour capacities, judging blow-ups.

``jcmps.integrate`` compiles a chunk of steps (``run_chunk``); this module runs such chunks, for every caller
(``Simulation``, ``jcmps.batch`` sweeps, ``jcmps.differentiable.Rollout`` and the benchmarks):

* **capacities** — ``fit_capacity`` is the one grow-and-redo loop: a chunk whose neighbour lists overflowed
  (``NeighbourUsage``) is redone from its start with the capacities grown (``CellGrid.grown``), so no neighbour is
  ever dropped; ``run_fitted_chunk`` applies it to ``run_chunk``;
* **blow-ups** — ``blowup_flags`` holds the criteria, on host arrays and on traced device arrays alike;
  ``blown_up`` combines them (a sweep freezes a member on the device with it) and ``first_blowup`` names the first
  failing step of a chunk with the message a run reports;
* **a run's chunk loop** — ``Schedule`` cuts a run into chunks (a fixed step count, or until a stop time with the
  adaptive step) and ``drive`` runs them, stopping at a blow-up, with hooks that save records and snapshots and
  report progress (``Simulation.run`` fills them with its HDF5 writer and progress bar).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .config import RunOptions, SolverOptions
from .compile_cache import chunk_program
from .integrate import run_chunk
from .model import Model, StepRecord
from .particles import Physics, State

MAX_REDO = 50  # redone chunks after which an overflowing run is given up


class SimulationError(RuntimeError):
    """A run that stopped for a numerical reason (blow-up, PPE failure); the output keeps the last good chunk.

    ``str(err)`` is the message naming the step and the cause; ``err.result`` holds what ran up to there.
    """

    def __init__(self, message: str, result: Any = None):
        super().__init__(message)
        self.result = result


# ----------------------------------------------------------------------------------------------------------------
# Neighbour capacities: one grow-and-redo loop
# ----------------------------------------------------------------------------------------------------------------


class NeighbourUsage(NamedTuple):
    """What a chunk needed of the neighbour capacities: overflow flags and the largest counts seen."""

    cell_overflow: bool
    list_overflow: bool
    max_cell_count: int
    max_neighbors: int

    @classmethod
    def of(cls, rec: Any, taken: Any = None) -> NeighbourUsage:
        """The usage over a chunk's records (a ``StepRecord`` or a dict with the same field names, host arrays),
        counting only the steps where ``taken`` is true (default all)."""
        get = rec.__getitem__ if isinstance(rec, dict) else lambda k: getattr(rec, k)
        mask = True if taken is None else np.asarray(taken)

        def pick(name, empty):
            return np.where(mask, np.asarray(get(name)), empty)

        return cls(bool(np.any(pick("cell_overflow", False))), bool(np.any(pick("list_overflow", False))),
                   int(np.max(pick("max_cell_count", 0), initial=0)), int(np.max(pick("max_neighbors", 0), initial=0)))

    @property
    def overflowed(self) -> bool:
        return bool(self.cell_overflow or self.list_overflow)

    def grown(self, model: Model) -> Model:
        """``model`` with the capacities this usage needs (``CellGrid.grown``)."""
        return model.with_grid(model.grid.grown(self.cell_overflow, self.list_overflow, self.max_cell_count,
                                                self.max_neighbors))


def fit_capacity(run: Callable[[Model], tuple[Any, NeighbourUsage]], model: Model,
                 on_grow: Callable[[Model], None] | None = None, max_redo: int = MAX_REDO) -> tuple[Any, Model]:
    """``run(model)`` again and again, the neighbour capacities grown after each overflow, until it fits.

    ``run`` returns (its output, the ``NeighbourUsage`` of what it ran); ``on_grow(new_model)`` is called after
    each growth, before the redo (to log it, or to drop what was compiled for the old capacities). Returns (the
    output of the run that fitted, its model); raises ``SimulationError`` after ``max_redo`` redone runs.
    """
    for _ in range(max_redo + 1):
        out, usage = run(model)
        if not usage.overflowed:
            return out, model
        model = usage.grown(model)
        if on_grow is not None:
            on_grow(model)
    g = model.grid
    raise SimulationError(f"the neighbour capacities kept overflowing ({g.cell_capacity} per three-cell run, "
                          f"{g.max_neighbors} per particle after {max_redo} redone chunks)")


def run_fitted_chunk(state: State, phys: Physics, model: Model, n: int, n_active: int | None = None,
                     t_stop: float | None = None, on_grow: Callable[[Model], None] | None = None
                     ) -> tuple[State, StepRecord, Model]:
    """``run_chunk`` of ``n`` steps, redone with grown capacities until no neighbour list overflows.

    With ``n_active`` or ``t_stop`` the chunk is the masked one (the first ``n_active`` steps, while the time is
    below ``t_stop``) and the records of the steps not taken are cut off; without them it is the plain scan.
    Returns (final state, host records of the steps taken, the model that fitted).
    """
    masked = n_active is not None or t_stop is not None
    args = ()
    if masked:
        args = (jnp.asarray(n if n_active is None else n_active, jnp.int32),
                jnp.asarray(math.inf if t_stop is None else t_stop, state.time.dtype))

    def run(m: Model):
        program = chunk_program(run_chunk, m, n, (state, phys, *args))  # loaded from disk when cached
        new_state, rec = run_chunk(state, phys, m, n, *args) if program is None else program(state, phys, *args)
        rec = jax.device_get(rec)
        if masked:
            taken = int(np.sum(np.asarray(rec.time) > 0))  # skipped steps report time 0; taken ones are later
            if taken < n:
                rec = jax.tree.map(lambda a: a[:taken], rec)
        return (new_state, rec), NeighbourUsage.of(rec)

    (new_state, rec), model = fit_capacity(run, model, on_grow)
    return new_state, rec, model


# ----------------------------------------------------------------------------------------------------------------
# Blow-up criteria: one function for host and device arrays
# ----------------------------------------------------------------------------------------------------------------


def blowup_flags(rec: StepRecord, solver: SolverOptions, speed_limit) -> dict[str, Any]:
    """The blow-up criteria of step records (NumPy or traced JAX arrays, one step or a chunk), in the order a
    message reports them: ``finite`` (a non-finite pressure, position or velocity), ``speed`` (a fluid particle
    moving more than l0 in its step: speed above ``speed_limit`` = l0/Δt, over ``dt_ratio`` with the adaptive
    step), ``dense`` / ``sparse`` (a fluid particle's number density above ``solver.max_n_ratio`` n0, or off the
    free surface below ``solver.min_n_ratio`` n0) and, when the solver stops on failure, ``ppe`` (a PPE that did
    not reach its tolerance)."""
    flags = {"finite": ~rec.finite, "speed": rec.max_speed > speed_limit / rec.dt_ratio,
             "dense": rec.n_ratio_max > solver.max_n_ratio, "sparse": rec.n_ratio_min < solver.min_n_ratio}
    if solver.stop_on_failure:
        flags["ppe"] = ~rec.converged
    return flags


def blown_up(rec: StepRecord, solver: SolverOptions, speed_limit) -> Any:
    """True where a step meets any of the ``blowup_flags`` criteria (host or device arrays)."""
    flags = list(blowup_flags(rec, solver, speed_limit).values())
    bad = flags[0]
    for f in flags[1:]:
        bad = bad | f
    return bad


_QUANTITIES = ((1, "pressure"), (2, "position"), (4, "velocity"))


def first_blowup(rec: StepRecord, solver: SolverOptions, speed_limit: float, before: StepRecord | None = None,
                 phase_of: Callable[[int], str] | None = None) -> tuple[int, str] | None:
    """The first step of a chunk (host records) that shows a blow-up (``blowup_flags``), and a message naming the
    quantity and the particle(s); for a non-finite value also how many particles, the first of them, and the
    extremes of the last good step, where the blow-up began (a NaN spreads to every particle through the solve).

    ``before`` is the record of the step before the chunk (for the "last good step" of a blow-up at its first
    step); ``phase_of(i)`` names particle i's phase in the message. Returns (index in the chunk, message) or
    None.
    """

    def who(i) -> str:
        i = int(i)
        return f"particle {i} ({phase_of(i)})" if phase_of is not None and i >= 0 else f"particle {i}"

    rec = jax.tree.map(np.asarray, rec)
    flags = blowup_flags(rec, solver, speed_limit)
    bad = blown_up(rec, solver, speed_limit)
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    cause = next(name for name, f in flags.items() if f[k])
    if cause == "finite":
        what = [name for bit, name in _QUANTITIES if int(rec.nonfinite_quantity[k]) & bit] or ["pressure"]
        msg = (f"non-finite {'/'.join(what)} at {int(rec.nonfinite_count[k])} particle(s) (first: "
               f"{who(rec.nonfinite_particle[k])}): blow-up")
        last = jax.tree.map(lambda a: a[k - 1], rec) if k > 0 else before
        if last is not None:
            msg += (f"; the step before, fluid {who(last.fastest)} moved at {float(last.max_speed):.3g} m/s "
                    f"and {who(last.n_max_particle)} had n = {float(last.n_ratio_max):.3g} n0")
        return k, msg
    if cause == "speed":
        step_limit = speed_limit / rec.dt_ratio
        return k, (f"fluid {who(rec.fastest[k])} moves at {float(rec.max_speed[k]):.3g} m/s, more than l0 per "
                   f"step (limit {float(np.broadcast_to(step_limit, bad.shape)[k]):.3g} m/s): blow-up")
    if cause == "dense":
        return k, (f"fluid {who(rec.n_max_particle[k])} has number density n = {float(rec.n_ratio_max[k]):.3g} "
                   f"n_ref (n0; with a gas, the EOS density of the particle or of its neighbours), above "
                   f"solver.max_n_ratio = {solver.max_n_ratio:g} (particles piled up): blow-up")
    if cause == "sparse":
        return k, (f"fluid {who(rec.n_min_particle[k])} has number density n = "
                   f"{float(rec.n_ratio_min[k]):.3g} n_ref off the free surface, below solver.min_n_ratio = "
                   f"{solver.min_n_ratio:g}: blow-up")
    return k, (f"the PPE did not converge (relative residual {float(rec.residual[k]):.3g} after "
               f"{int(rec.cg_iters[k])} iterations, tolerance {solver.tol:g})")


# ----------------------------------------------------------------------------------------------------------------
# A run's chunk loop
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Schedule:
    """How a run is cut into chunks of ``chunk`` steps: with a fixed Δt, ``n_total`` steps (the last chunk ends
    early); with the adaptive step (``t_stop`` set: t_end − Δt/2), chunks until the time reaches ``t_stop``, the
    first step at or after it ending the run. A snapshot falls every ``snap_every`` chunks and at the end."""

    chunk: int
    n_total: int
    snap_every: int
    t_stop: float | None = None

    @classmethod
    def plan(cls, run: RunOptions, dt: float, t_end: float, t_start: float = 0.0) -> Schedule:
        """The schedule of a run from ``t_start`` to ``t_end`` at Δt ``dt``: snapshots fall on chunk ends, so no
        chunk is longer than ``run.output_interval``."""
        n_total = max(1, math.ceil((t_end - t_start) / dt - 1e-9))
        chunk = min(run.chunk_steps, n_total)
        if run.output_interval > 0:
            chunk = max(1, min(chunk, round(run.output_interval / dt)))
        n_chunks = math.ceil(n_total / chunk)
        snap_every = max(1, round(run.output_interval / (chunk * dt))) if run.output_interval > 0 else n_chunks
        return cls(chunk, n_total, snap_every, t_end - 0.5 * dt if run.adaptive_dt > 0 else None)

    @property
    def n_chunks(self) -> int:
        """Chunks of a fixed-Δt run (with the adaptive step: the count if no step were shortened)."""
        return math.ceil(self.n_total / self.chunk)

    def done(self, c: int, state: State) -> bool:
        """True when the run is over before chunk ``c`` (from state ``state``)."""
        if self.t_stop is not None:
            return float(state.time) >= self.t_stop
        return c >= self.n_chunks

    def n_active(self, c: int) -> int:
        """Steps chunk ``c`` takes at most."""
        return self.chunk if self.t_stop is not None else min(self.chunk, self.n_total - c * self.chunk)

    def snapshot_due(self, c: int, state: State) -> bool:
        """True when a snapshot follows chunk ``c`` (ending at ``state``)."""
        at_end = self.t_stop is not None and self.done(c + 1, state)
        return (c + 1) % self.snap_every == 0 or c == self.n_chunks - 1 or at_end


@dataclass
class Hooks:
    """What ``drive`` calls: ``records(rec)`` after every chunk (also with the good part of a failing one),
    ``snapshot(state)`` when the schedule asks for one, ``progress(n_steps, state, rec)`` after a good chunk."""

    records: Callable[[StepRecord], None] | None = None
    snapshot: Callable[[State], None] | None = None
    progress: Callable[[int, State, StepRecord], None] | None = None


@dataclass
class RunState:
    """Where a driven run stands (updated chunk by chunk, so it is right even when a chunk raises): the state after
    the last good chunk, the records so far, status ``running``/``complete``/``failed`` and its message, and the
    wall time of each chunk."""

    state: State
    records: list[StepRecord] = field(default_factory=list)
    status: str = "running"
    message: str = ""
    chunk_wall_s: list[float] = field(default_factory=list)


def drive(chunk: Callable[[State, int, int, float | None], tuple[State, StepRecord]], run: RunState, c0: int,
          schedule: Schedule, judge: Callable[[StepRecord, StepRecord | None], tuple[int, str] | None],
          hooks: Hooks | None = None) -> RunState:
    """Run chunks ``c0``, ``c0`` + 1, … of ``schedule`` from ``run.state`` until it ends or a chunk blows up.

    ``chunk(state, n, n_active, t_stop)`` runs one chunk (``Simulation.chunk``: capacities fitted) and returns
    the final state and the host records of the steps taken; ``judge(rec, last)`` returns (step index, cause) of
    its first blown-up step, ``last`` being the record of the step before the chunk. A blow-up keeps the steps
    before it (``hooks.records``) and ends the run ``failed`` with the message ``step K: cause``; otherwise it
    ends ``complete``. ``run`` is updated in place and returned.
    """
    hooks = Hooks() if hooks is None else hooks
    last = None
    c = c0
    while not schedule.done(c, run.state):
        tc = time.perf_counter()
        new_state, rec = chunk(run.state, schedule.chunk, schedule.n_active(c), schedule.t_stop)
        run.chunk_wall_s.append(time.perf_counter() - tc)
        bad = judge(rec, last)
        if bad is not None:
            k, why = bad
            run.status, run.message = "failed", f"step {int(run.state.step) + k + 1}: {why}"
            good = jax.tree.map(lambda a: a[:k], rec)
            run.records.append(good)
            if hooks.records:
                hooks.records(good)
            return run
        run.records.append(rec)
        last = jax.tree.map(lambda a: a[-1], rec)
        run.state = new_state
        if hooks.records:
            hooks.records(rec)
        if hooks.snapshot and schedule.snapshot_due(c, new_state):
            hooks.snapshot(new_state)
        if hooks.progress:
            hooks.progress(len(rec.time), new_state, rec)
        c += 1
    run.status = "complete"
    return run


__all__ = ["Hooks", "NeighbourUsage", "RunState", "Schedule", "SimulationError", "blowup_flags", "blown_up",
           "drive", "first_blowup", "fit_capacity", "run_fitted_chunk"]
