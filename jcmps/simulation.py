"""Resolve a configuration, build a scene and run it chunk by chunk.

A run configuration has five parts, each a TOML table (all optional but ``scene``)::

    scene = "dam_break"      # a built-in scene name
    [params]                 # the scene's parameters (``jcmps scenes`` lists them)
    [scheme]                 # jcmps.config.Scheme
    [solver]                 # jcmps.config.SolverOptions
    [run]                    # jcmps.config.RunOptions (defaults depend on the scene)

Overrides ``key=value`` name a table and a key (``scheme.ecs=false``, ``run.t_end=0.5``); a bare key is a scene
parameter (``l0=0.005``). Values are parsed as TOML (numbers, booleans, lists), else taken as strings.

The host loop (``jcmps.driver.drive``) runs compiled chunks of ``run.chunk_steps`` steps. After each chunk it
checks the neighbour-list capacities (an overflow grows them and redoes the chunk from its saved start state, so no
neighbour is ever dropped), non-finite values, and PPE convergence, then appends the records to the HDF5 file and
takes snapshots.
"""

from __future__ import annotations

import dataclasses
import math
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import eos, neighbors, xdmf
from .version import __version__
from .config import ConfigError, RunOptions, Scheme, SolverOptions, as_table, from_table
from .io import Writer, last_snapshot
from .particles import DUMMY, FLUID, INACTIVE, Physics, State, make_state
from . import scenes  # noqa: F401  (registers the built-in scenes)
from .scenes import base as scene_base
from .driver import Hooks, RunState, Schedule, SimulationError, drive, first_blowup, run_fitted_chunk
from .model import Model, StepRecord

TABLES = ("params", "scheme", "solver", "run")


@dataclass(frozen=True)
class RunConfig:
    """A fully resolved configuration."""

    scene: str
    params: Any
    scheme: Scheme
    solver: SolverOptions
    run: RunOptions

    def to_dict(self) -> dict[str, Any]:
        return {"scene": self.scene, "params": as_table(self.params), "scheme": as_table(self.scheme),
                "solver": as_table(self.solver), "run": as_table(self.run)}

    def to_toml(self) -> str:
        return dumps_toml(self.to_dict())


def toml_value(v: Any) -> str:
    """A scalar or list as a TOML value (``1e-3``, ``true``, ``"text"``, ``[1, 2]``, ``inf``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def dumps_toml(d: dict[str, Any]) -> str:
    """Write a dict of scalars and one level of tables as TOML."""
    lines = [f"{k} = {toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines.extend(f"{kk} = {toml_value(vv)}" for kk, vv in v.items())
    return "\n".join(lines) + "\n"


def parse_override(item: str) -> tuple[str, str, Any]:
    """``"scheme.ecs=false"`` → ("scheme", "ecs", False); a bare key goes to ``params``."""
    if "=" not in item:
        raise ConfigError(f"--set expects key=value, got {item!r}")
    key, raw = item.split("=", 1)
    key, raw = key.strip(), raw.strip()
    table, _, name = key.rpartition(".")
    table = table or "params"
    if table not in TABLES:
        raise ConfigError(f"unknown table {table!r} in --set {item!r}; tables: {', '.join(TABLES)}")
    try:
        value = tomllib.loads(f"v = {_tuple_as_array(raw)}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return table, name, value


def _tuple_as_array(raw: str) -> str:
    """A parenthesised tuple as ``jcmps scenes`` prints it, ``(0.003, 0.015)`` or ``(0.16,)``, as the TOML array
    ``[0.003, 0.015]`` (TOML allows the trailing comma); parentheses inside quoted strings are left alone. Any other
    text is returned unchanged."""
    if not (raw.startswith("(") and raw.endswith(")")):
        return raw
    out, quote, escaped = [], None, False
    for ch in raw:
        if escaped:
            escaped = False
        elif quote:
            escaped = quote == '"' and ch == "\\"
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        else:
            ch = {"(": "[", ")": "]"}.get(ch, ch)
        out.append(ch)
    return "".join(out)


def read_toml(source: str | Path, what: str) -> dict[str, Any]:
    """The table of a TOML file, or a ConfigError naming the file (``what``: "scene file", "sweep file")."""
    path = Path(source)
    if not path.exists():
        raise ConfigError(f"{what} {str(path)!r} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from None


def load_config(source: str | Path | dict[str, Any], overrides: list[str] | dict[str, Any] | None = None) -> RunConfig:
    """Resolve a scene name, a TOML file path or a dict, plus overrides, into a validated ``RunConfig``."""
    if isinstance(source, dict):
        doc = dict(source)
    elif isinstance(source, Path) or str(source).endswith(".toml"):
        doc = read_toml(source, "scene file")
    else:
        doc = {"scene": str(source)}
    for key in doc:
        if key not in ("scene",) + TABLES:
            raise ConfigError(f"unknown top-level key {key!r}; expected scene, {', '.join(TABLES)}")
    if "scene" not in doc:
        raise ConfigError("the configuration names no scene (scene = \"...\")")
    if not isinstance(doc["scene"], str):
        raise ConfigError(f"scene must be a string, got {doc['scene']!r}")
    tables = {t: dict(doc.get(t, {})) if isinstance(doc.get(t, {}), dict) else doc[t] for t in TABLES}
    if isinstance(overrides, dict):
        overrides = [f"{k}={toml_value(v)}" for k, v in overrides.items()]
    for item in overrides or []:
        t, k, v = parse_override(item)
        if not isinstance(tables[t], dict):
            raise ConfigError(f"[{t}] must be a table")
        tables[t][k] = v
    spec = scene_base.get(doc["scene"])
    cfg = RunConfig(
        scene=spec.name,
        params=from_table(spec.params, tables["params"], "params"),
        scheme=from_table(Scheme, tables["scheme"], "scheme", base=spec.scheme),
        solver=from_table(SolverOptions, tables["solver"], "solver", base=SolverOptions(**spec.solver)),
        run=from_table(RunOptions, tables["run"], "run", base=spec.run),
    )
    cfg.scheme.validate()
    cfg.solver.validate()
    cfg.run.validate()
    return cfg


@dataclass
class Result:
    """A finished (or stopped) run: step records, final state and where the output went."""

    config: RunConfig
    records: StepRecord  # NumPy arrays with a leading step axis
    state: State
    probe_names: list[str]
    dt: float
    wall_s: float
    path: Path | None
    status: str
    message: str = ""
    region_names: list[str] = dataclasses.field(default_factory=list)
    phase_names: list[str] = dataclasses.field(default_factory=list)
    body_names: list[str] = dataclasses.field(default_factory=list)
    chunk_wall_s: list[float] = dataclasses.field(default_factory=list)  # wall time of each chunk (the first compiles)

    def body(self, name: str) -> dict[str, np.ndarray]:
        """A rigid body's history: ``time``, ``x``, ``y`` (displacement), ``u``, ``v``, ``fx``, ``fy`` (fluid force
        per unit span) and ``peak_pressure`` (largest wall-particle pressure)."""
        k = self.body_names.index(name)
        r = self.records
        return {"time": r.time, "x": r.body_pos[:, k, 0], "y": r.body_pos[:, k, 1], "u": r.body_vel[:, k, 0],
                "v": r.body_vel[:, k, 1], "fx": r.body_force[:, k, 0], "fy": r.body_force[:, k, 1],
                "peak_pressure": r.body_peak[:, k]}

    @property
    def compile_s(self) -> float:
        """Estimated JIT compile time: the first chunk's wall time less the median of the others (0 if one)."""
        w = self.chunk_wall_s
        return max(0.0, w[0] - float(np.median(w[1:]))) if len(w) > 1 else 0.0

    def probe(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(time, pressure) of a pressure probe, or of a region probe's mean pressure."""
        if name in self.region_names:
            return self.records.time, self.records.regions[:, self.region_names.index(name), 0]
        return self.records.time, self.records.probes[:, self.probe_names.index(name)]

    def region_area(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(time, area [m²]) of a region probe's phase."""
        return self.records.time, self.records.regions[:, self.region_names.index(name), 1]

    def region_count(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(time, number of particles) of a region probe's phase inside its box."""
        return self.records.time, self.records.regions[:, self.region_names.index(name), 2]

    def region_volume_pressure(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(time, volume-weighted mean pressure Σ p_i A_i / Σ A_i [Pa]) of a region probe's phase inside its box."""
        return self.records.time, self.records.regions[:, self.region_names.index(name), 3]

    def phase_count(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(time, number of active fluid particles) of a phase."""
        return self.records.time, self.records.phase_count[:, self.phase_names.index(name)]

    def phase_area(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(time, area [m²]) of a whole phase."""
        return self.records.time, self.records.phase_area[:, self.phase_names.index(name)]

    def summary(self) -> dict[str, Any]:
        r = self.records
        return {
            "scene": self.config.scene,
            "status": self.status,
            "steps": int(len(r.time)),
            "t_end": float(r.time[-1]) if len(r.time) else 0.0,
            "dt": self.dt,
            "n_fluid": int(r.n_fluid[-1]) if len(r.time) else 0,
            "cg_iters_mean": float(np.mean(r.cg_iters)) if len(r.time) else 0.0,
            "residual_max": float(np.max(r.residual)) if len(r.time) else 0.0,
            "wall_s": round(self.wall_s, 3),
            "ms_per_step": round(1e3 * self.wall_s / max(len(r.time), 1), 3),
            "probe_peaks_pa": {n: float(np.max(r.probes[:, k])) for k, n in enumerate(self.probe_names)}
            if len(r.time) else {},
            "bodies": {n: {"peak_force_y": float(np.max(r.body_force[:, k, 1])), "final_vy": float(r.body_vel[-1, k, 1]),
                           "peak_pressure": float(np.max(r.body_peak[:, k]))}
                       for k, n in enumerate(self.body_names)} if len(r.time) else {},
            "output": str(self.path) if self.path else None,
        }


class Simulation:
    """A scene built from a ``RunConfig``: initial state, traced physics and the static model."""

    def __init__(self, config: RunConfig, capacity: int | None = None):
        self.config = config
        spec = scene_base.get(config.scene)
        self.setup = spec.build(config.params)
        s = self.setup
        self.dt = self._time_step()
        re_max = max(config.scheme.re_n, config.scheme.re_ppe) * s.l0
        grid = neighbors.make_grid(s.lower, s.upper, re_max, s.l0, re_max)
        gas_phases = tuple(k for k, ph in enumerate(s.phases) if ph.gas)
        if gas_phases and not config.scheme.multiphase:
            raise ConfigError("the scene has a gas phase: it needs scheme.multiphase = true")
        adiabatic = any(ph.gamma > 0 for ph in s.phases)
        self.model = Model(config.scheme, config.solver, grid, s.l0, s.probes, s.regions, len(s.phases), gas_phases,
                           tuple(s.bodies), config.run.time_stepping, adiabatic)
        outside = ~np.asarray(neighbors.inside(jnp.asarray(s.pos), grid))
        if outside.any():
            raise ConfigError(f"{int(outside.sum())} particles start outside the domain {s.lower}–{s.upper}")
        body_vel = np.array([[m.vx[0], m.vy[0]] for m in s.bodies]).reshape(-1, 2)
        self.state = make_state(s.pos, s.kind, s.phase, s.vel, capacity, s.body, s.normal, body_vel)
        self.model = dataclasses.replace(self.model, pair_rows=non_dummy_ranges(np.asarray(self.state.kind)))
        self.capacity_log: list[dict[str, int]] = []  # each growth: the chunk's first step and the new capacities
        self.physics = Physics(
            rho=jnp.array([ph.rho for ph in s.phases]),
            nu=jnp.array([ph.nu for ph in s.phases]),
            cs=jnp.array([ph.cs for ph in s.phases]),
            gravity=jnp.array(s.gravity, dtype=float),
            dt=jnp.asarray(self.dt),
            ecs_bounds=jnp.asarray(s.ecs_bounds, dtype=float),
            gamma=jnp.array([float(ph.gamma) for ph in s.phases]) if adiabatic else None,
            p_atm=jnp.asarray(float(getattr(config.params, "p_atm", eos.P_ATM))) if adiabatic else None,
        )

    def _time_step(self) -> float:
        s, run = self.setup, self.config.run
        if not s.u_ref > 0:
            raise ConfigError(f"the scene's reference speed is {s.u_ref!r} m/s (no flow scale, e.g. gravity = 0):"
                              " it must be positive to set dt from the Courant number")
        dt = run.dt if run.dt > 0 else min(run.courant * s.l0 / s.u_ref, s.dt_max)
        courant = s.u_ref * dt / s.l0
        if courant > run.max_courant:
            raise ConfigError(
                f"run.dt = {dt:g} s gives a Courant number u_ref dt / l0 = {courant:.3g} (u_ref = {s.u_ref:.3g} m/s),"
                f" above run.max_courant = {run.max_courant}; use dt <= {run.max_courant * s.l0 / s.u_ref:.3g} s"
            )
        nu_max = max(ph.nu for ph in s.phases)
        if nu_max > 0 and dt > 0.1 * s.l0**2 / nu_max:
            raise ConfigError(
                f"run.dt = {dt:g} s exceeds the viscous limit 0.1 l0^2 / nu = {0.1 * s.l0**2 / nu_max:.3g} s"
            )
        return float(dt)

    @property
    def n_particles(self) -> int:
        return int(np.sum(np.asarray(self.state.kind) != INACTIVE))

    @property
    def n_fluid(self) -> int:
        return int(np.sum(np.asarray(self.state.kind) == FLUID))

    def limits(self) -> dict[str, float]:
        """The time-step ratios of this run: Courant number u_ref Δt/l0, viscous Δt ν/l0² (limit 0.1) and the gas
        acoustic number Δt Cs_g/l0 (above 1 the semi-implicit κ term stays stable but damps acoustics)."""
        s = self.setup
        nu_max = max(ph.nu for ph in s.phases)
        out = {"dt": self.dt, "courant": s.u_ref * self.dt / s.l0, "viscous": self.dt * nu_max / s.l0**2}
        gas_cs = [ph.cs for ph in s.phases if ph.gas]
        if gas_cs:
            out["acoustic"] = self.dt * max(gas_cs) / s.l0
        return out

    def run(self, out: str | Path | None = None, progress: bool | None = None, t_end: float | None = None,
            resume: bool = False) -> Result:
        """Run from the current state to the time ``t_end`` (default ``run.t_end``), writing HDF5 to ``out`` if
        given. A second call continues: ``run(t_end=0.1)`` then ``run(t_end=0.3)`` ends at t = 0.3 s, as one
        ``run(t_end=0.3)`` would.

        With ``resume``, ``out`` is an existing run file of this configuration: the run continues from its last
        snapshot (state and neighbour capacities restored, later records cut back), so the file ends as an
        uninterrupted run's would. The returned records then cover the continued part only.
        """
        cfg = self.config
        t_end = cfg.run.t_end if t_end is None else t_end
        t_start = 0.0 if resume else float(self.state.time)  # a resumed run counts its steps from t = 0
        if t_end <= t_start + 0.5 * self.dt:
            raise ConfigError(f"t_end = {t_end:g} s is not after the simulation's time t = {t_start:g} s")
        schedule = Schedule.plan(cfg.run, self.dt, t_end, t_start)
        show = cfg.run.progress if progress is None else progress
        names = [p.name for p in self.setup.probes]
        region_names = [r.name for r in self.setup.regions]
        phase_names = [ph.name for ph in self.setup.phases]
        body_names = [b.name for b in self.setup.bodies]
        writer, state, c0 = self._open(out, resume, schedule, names, region_names, phase_names, body_names)
        bar = None
        if show:
            from tqdm.auto import tqdm

            bar = tqdm(total=schedule.n_total, initial=min(c0 * schedule.chunk, schedule.n_total), unit="step",
                       desc=cfg.scene, leave=False)
        run = RunState(state)
        t0 = time.perf_counter()
        try:
            drive(self.chunk, run, c0, schedule, self._judge, self._hooks(writer, bar))
        except BaseException:  # interrupted (Ctrl-C, an error): the file keeps its chunks and says so
            run.status, run.message = "interrupted", f"interrupted after step {int(run.state.step)}"
            raise
        finally:
            if bar:
                bar.close()
            wall = time.perf_counter() - t0
            if writer:
                writer.close(run.status if run.status != "complete" or run.records or c0 >= schedule.n_chunks
                             else "failed", steps=int(run.state.step), wall_s=wall, message=run.message)
                xdmf.write(writer.path)
        self.state = run.state
        stacked = jax.tree.map(lambda *a: np.concatenate(a), *run.records) if run.records else None
        result = Result(cfg, stacked, run.state, names, self.dt, wall, Path(out) if out else None, run.status,
                        run.message, region_names, phase_names, body_names, run.chunk_wall_s)
        if run.status == "failed":
            raise SimulationError(run.message, result)
        return result

    def _open(self, out, resume: bool, schedule: Schedule, names, region_names, phase_names, body_names
              ) -> tuple[Writer | None, State, int]:
        """(the run file's writer or None, the start state, the first chunk's index) of a new or resumed run."""
        if out is None:
            return None, self.state, 0
        if resume:
            snap = last_snapshot(out)
            state = self._state_from(snap)
            step = int(snap["step"])
            if step >= schedule.n_total:  # already at t_end: nothing left to run
                c0 = schedule.n_chunks
            elif step % schedule.chunk:
                raise ConfigError(f"{out}: its last snapshot (step {step}) is not on a chunk boundary")
            else:
                c0 = step // schedule.chunk
            return Writer.reopen(out, names, region_names, phase_names, step, body_names), state, c0
        cfg = self.config
        writer = Writer(
            out,
            {"config": cfg.to_toml(), "version": __version__, "scene": cfg.scene, "dt": self.dt,
             "l0": self.setup.l0, "n_particles": self.n_particles, "n_fluid": self.n_fluid},
            names,
            self.state.capacity,
            region_names,
            phase_names,
            body_names,
        )
        writer.snapshot(self.state, self.model.grid)
        return writer, self.state, 0

    def _hooks(self, writer: Writer | None, bar) -> Hooks:
        """The chunk loop's hooks: records and snapshots into ``writer``, progress into the bar ``bar``."""
        hooks = Hooks()
        if writer:
            hooks.records = writer.append_records
            hooks.snapshot = lambda state: writer.snapshot(state, self.model.grid)
        if bar:
            def progress(n: int, state: State, rec: StepRecord) -> None:
                bar.update(n)
                bar.set_postfix(t=f"{float(state.time):.4f}s", cg=int(np.mean(rec.cg_iters)))

            hooks.progress = progress
        return hooks

    def _judge(self, rec: StepRecord, before: StepRecord | None) -> tuple[int, str] | None:
        """The first blown-up step of a chunk and its cause (``jcmps.driver.first_blowup``), or None."""
        return first_blowup(rec, self.config.solver, self.setup.l0 / self.dt, before, self.phase_of)

    def phase_of(self, i: int) -> str:
        """The name of particle i's phase (for messages)."""
        k = int(np.asarray(self.state.phase)[i])
        return self.setup.phases[k].name if 0 <= k < len(self.setup.phases) else f"phase {k}"

    def _state_from(self, snap: dict[str, Any]) -> State:
        """The state stored in a snapshot (anchors come from the scene), with its neighbour capacities."""
        if snap["x"].shape[0] != self.state.capacity:
            raise ConfigError("the run file's particle capacity does not match its configuration's scene")
        self.model = self.model.with_grid(
            self.model.grid.with_capacity(int(snap["cell_capacity"]), int(snap["max_neighbors"]))
        )
        pos = np.stack([snap["x"], snap["y"]])
        vel = np.stack([snap["u"], snap["v"]])
        body = np.asarray(self.state.body)
        first = [int(np.argmax(body == b)) for b in range(len(self.setup.bodies))]  # a particle of each body
        start = np.asarray(self.state.pos)
        body_pos = np.array([pos[:, i] - start[:, i] for i in first]).reshape(-1, 2)
        body_vel = np.array([vel[:, i] for i in first]).reshape(-1, 2)
        return self.state._replace(
            body_pos=jnp.asarray(body_pos),
            body_vel=jnp.asarray(body_vel),
            pos=jnp.asarray(pos),
            vel=jnp.asarray(vel),
            p=jnp.asarray(snap["p"]),
            kind=jnp.asarray(snap["kind"], dtype=jnp.int32),
            phase=jnp.asarray(snap["phase"], dtype=jnp.int32),
            time=jnp.asarray(float(snap["time"])),
            step=jnp.asarray(int(snap["step"]), dtype=jnp.int32),
            n_left=jnp.asarray(int(snap["n_left"]), dtype=jnp.int32),
        )

    def chunk(self, state: State, n: int, n_active: int | None = None, t_stop: float | None = None
              ) -> tuple[State, StepRecord]:
        """One compiled chunk of ``n`` steps from ``state``, of which the first ``n_active`` (default all) are
        taken, and only while the time is below ``t_stop`` (default no limit); a neighbour-capacity overflow grows
        the capacities (``self.model``, logged in ``capacity_log``) and redoes it (``jcmps.driver.
        run_fitted_chunk``). Returns the final state and the host records of the steps taken."""
        start = int(state.step)

        def grew(model: Model) -> None:
            self.capacity_log.append({"step": start, "cell_capacity": model.grid.cell_capacity,
                                      "max_neighbors": model.grid.max_neighbors})

        new_state, rec, self.model = run_fitted_chunk(state, self.physics, self.model, n,
                                                      n if n_active is None else n_active,
                                                      math.inf if t_stop is None else t_stop, grew)
        return new_state, rec


def non_dummy_ranges(kind: np.ndarray) -> tuple[tuple[int, int], ...]:
    """The runs [start, stop) of particle indices whose kind is not DUMMY (``Model.pair_rows``; a dummy particle
    keeps its kind for the whole run), or () where there is no dummy (every row: no rows to skip)."""
    keep = np.concatenate([[False], kind != DUMMY, [False]])
    edges = np.flatnonzero(np.diff(keep.astype(np.int8)))
    ranges = tuple((int(a), int(b)) for a, b in zip(edges[::2], edges[1::2]))
    return () if ranges == ((0, len(kind)),) else ranges


def run(scene: str | Path | dict[str, Any], out: str | Path | None = None, progress: bool | None = None,
        overrides: list[str] | dict[str, Any] | None = None, **params: Any) -> Result:
    """Load, build and run a scene in one call.

    ``jcmps.run("dam_break", l0=0.005, overrides={"scheme.ecs": False, "run.t_end": 0.5})``: keyword arguments
    are scene parameters, ``overrides`` takes dotted keys of any table.
    """
    items = dict(overrides or {}) if not isinstance(overrides, list) else {}
    items.update(params)
    extra = overrides if isinstance(overrides, list) else []
    cfg = load_config(scene, extra + [f"{k}={toml_value(v)}" for k, v in items.items()])
    return Simulation(cfg).run(out=out, progress=progress)


__all__ = ["Result", "RunConfig", "Simulation", "SimulationError", "load_config", "resume", "run"]


def resume(path: str | Path, progress: bool | None = None) -> Result:
    """Continue a killed or interrupted run from the last snapshot in its file (its own configuration)."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"--resume: {str(path)!r} does not exist")
    try:
        snap = last_snapshot(path)
    except (OSError, KeyError, ValueError) as e:
        raise ConfigError(f"--resume: {path} is not a readable jcmps run file ({e})") from None
    if snap["status"] == "complete":
        raise ConfigError(f"--resume: {path} is already complete")
    cfg = load_config(tomllib.loads(snap["config"]))
    return Simulation(cfg).run(out=path, progress=progress, resume=True)
