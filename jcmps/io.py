"""HDF5 output: written chunk by chunk in SWMR mode, so a file is readable while a run goes on and after a crash.

Layout of ``FILE.h5``:

* root attributes: ``config`` (the fully resolved configuration as TOML text), ``version``, ``scene``, ``dt``,
  ``l0``, ``n_particles``, ``status`` (``"running"`` until the run ends, then ``"complete"`` or ``"failed"``),
  and at the end ``steps``, ``wall_s``, ``message``.
* ``probes/<name>/time``, ``probes/<name>/pressure`` [s, Pa] for every pressure sensor;
  ``probes/front/time``, ``probes/front/x`` [s, m] for the surge front.
* ``probes/<region>/{time, pressure, area, count}`` for every region probe (a gas pocket: mean pressure, area [m²],
  number of particles).
* ``phases/<phase>/{time, area, count}``: the area (2D volume) and the number of active fluid particles of each
  phase.
* ``bodies/<body>/{time, x, y, u, v, fx, fy, peak_pressure}``: each rigid body's displacement from its start [m],
  velocity [m/s], fluid force per unit span [N/m] and the largest pressure on its wall particles [Pa].
* ``solver/{time, cg_iters, residual, initial_residual, converged, n_fluid, mean_n_ratio, max_speed}`` per step,
  and the conservation monitors ``solver/{momentum_x, momentum_y, kinetic_energy, potential_energy}`` of the fluid
  (per unit span, m = ρ0 l0²).
* ``snapshots/{time, step, n_left, cell_capacity, max_neighbors}`` (S,) and ``snapshots/{x, y, u, v, p, kind,
  phase}`` (S, N) at the output interval: everything a run needs to continue from there (``--resume``).

``FILE.xmf`` beside it (``jcmps.xdmf``) lets ParaView open the snapshots directly.

All datasets are created up front with an unlimited first axis, then SWMR mode is switched on; each chunk is
appended and flushed. A killed run leaves ``status = "running"``, i.e. partial, with every completed chunk; it
stays readable (in SWMR read mode, as ``read`` opens it) and ``Writer.reopen`` continues it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

SOLVER_FIELDS = ("cg_iters", "residual", "initial_residual", "converged", "n_fluid", "mean_n_ratio", "max_speed",
                 "momentum_x", "momentum_y", "kinetic_energy", "potential_energy", "p_max",
                 "n_ratio_max", "n_ratio_min")
SNAPSHOT_FIELDS = ("x", "y", "u", "v", "p", "kind", "phase")
SNAPSHOT_META = ("n_left", "cell_capacity", "max_neighbors")
BODY_FIELDS = ("time", "x", "y", "u", "v", "fx", "fy", "peak_pressure")


# per region probe: its particle mean pressure, area, particle count and volume-weighted mean pressure, with time
REGION_FIELDS = ("time", "pressure", "area", "count", "pressure_volume_mean")


def _series(group, name, dtype=np.float64, width: int | None = None):
    shape, maxshape = ((0,), (None,)) if width is None else ((0, width), (None, width))
    chunks = (1024,) if width is None else (1, width)
    return group.create_dataset(name, shape=shape, maxshape=maxshape, dtype=dtype, chunks=chunks)


def _append(ds, values):
    values = np.asarray(values)
    n = ds.shape[0]
    ds.resize(n + values.shape[0], axis=0)
    ds[n:] = values


class Writer:
    """Appends a run's records and snapshots to an HDF5 file (see the module docstring for the layout)."""

    def __init__(self, path: str | os.PathLike, attrs: dict[str, Any], probe_names: list[str], n_particles: int,
                 region_names: list[str] = (), phase_names: list[str] = (), body_names: list[str] = ()):
        self.path = Path(path)
        if self.path.parent and not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = h5py.File(self.path, "w", libver="latest")
        for k, v in attrs.items():
            self.f.attrs[k] = v
        self.f.attrs["status"] = "running"
        self._create(probe_names, n_particles, region_names, phase_names, body_names)
        self.f.swmr_mode = True
        self.f.flush()

    @classmethod
    def reopen(cls, path: str | os.PathLike, probe_names, region_names, phase_names, steps: int,
               body_names=()) -> Writer:
        """Continue a run file: its contents, series cut back to ``steps`` rows (the last snapshot's step), are
        copied into a fresh SWMR file that then replaces it. (A writer killed in SWMR mode leaves consistency flags
        that forbid opening the file for writing again; reading it stays possible.)"""
        path = Path(path)
        tmp = path.with_name(path.name + ".resume")
        with h5py.File(path, "r", swmr=True) as old:
            attrs = {k: v for k, v in old.attrs.items() if k != "status"}
            n_particles = old["snapshots/x"].shape[1]
            self = cls(tmp, attrs, probe_names, n_particles, region_names, phase_names, body_names)
            for group in ("probes", "phases", "solver", "bodies"):
                if group not in old:
                    continue
                def copy(name, obj, group=group):
                    if isinstance(obj, h5py.Dataset):
                        _append(self.f[f"{group}/{name}"], obj[: min(obj.shape[0], steps)])
                old[group].visititems(copy)
            for name, ds in old["snapshots"].items():
                _append(self.f[f"snapshots/{name}"], ds[()])
        self.f.flush()
        os.replace(tmp, path)
        self.path = path
        return self

    def _create(self, probe_names, n_particles, region_names, phase_names, body_names=()) -> None:
        self.probe_names = list(probe_names)
        pg = self.f.create_group("probes")
        self.probe_ds = {}
        for name in self.probe_names + ["front"]:
            g = pg.create_group(name)
            self.probe_ds[name] = (_series(g, "time"), _series(g, "x" if name == "front" else "pressure"))
        self.region_names = list(region_names)
        self.region_ds = {}
        for name in self.region_names:
            g = pg.create_group(name)
            self.region_ds[name] = tuple(_series(g, k) for k in REGION_FIELDS)
        self.phase_names = list(phase_names)
        phg = self.f.create_group("phases")
        self.phase_ds = {}
        for name in self.phase_names:
            g = phg.create_group(name)
            self.phase_ds[name] = (_series(g, "time"), _series(g, "area"), _series(g, "count", np.int64))
        self.body_names = list(body_names)
        bg = self.f.create_group("bodies")
        self.body_ds = {}
        for name in self.body_names:
            g = bg.create_group(name)
            self.body_ds[name] = tuple(_series(g, k) for k in BODY_FIELDS)
        sg = self.f.create_group("solver")
        self.solver_time = _series(sg, "time")
        self.solver_ds = {k: _series(sg, k, np.int64 if k in ("cg_iters", "n_fluid", "converged") else np.float64)
                          for k in SOLVER_FIELDS}
        snap = self.f.create_group("snapshots")
        self.snap_time = _series(snap, "time")
        self.snap_step = _series(snap, "step", np.int64)
        self.snap_ds = {k: _series(snap, k, np.int32 if k in ("kind", "phase") else np.float64, n_particles)
                        for k in SNAPSHOT_FIELDS}
        self.snap_meta = {k: _series(snap, k, np.int64) for k in SNAPSHOT_META}

    def append_records(self, rec) -> None:
        """Append one chunk of ``StepRecord`` (NumPy arrays with a leading step axis) and flush."""
        t = np.asarray(rec.time)
        for k, name in enumerate(self.probe_names):
            ts, ps = self.probe_ds[name]
            _append(ts, t)
            _append(ps, np.asarray(rec.probes)[:, k])
        for k, name in enumerate(self.region_names):
            ts, *values = self.region_ds[name]
            _append(ts, t)
            for c, ds in enumerate(values):
                _append(ds, np.asarray(rec.regions)[:, k, c])
        for k, name in enumerate(self.phase_names):
            ts, ars, cs = self.phase_ds[name]
            _append(cs, np.asarray(rec.phase_count)[:, k])
            _append(ts, t)
            _append(ars, np.asarray(rec.phase_area)[:, k])
        for k, name in enumerate(self.body_names):
            pos, vel, force = (np.asarray(a)[:, k] for a in (rec.body_pos, rec.body_vel, rec.body_force))
            peak = np.asarray(rec.body_peak)[:, k]
            for ds, values in zip(self.body_ds[name], (t, pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1], force[:, 0],
                                                       force[:, 1], peak)):
                _append(ds, values)
        ts, xs = self.probe_ds["front"]
        _append(ts, t)
        _append(xs, rec.front)
        _append(self.solver_time, t)
        for k, ds in self.solver_ds.items():
            _append(ds, np.asarray(getattr(rec, k)).astype(ds.dtype))
        self.f.flush()

    def snapshot(self, state, grid) -> None:
        """Append one particle snapshot (with the neighbour capacities in use) and flush."""
        pos = np.asarray(state.pos)
        vel = np.asarray(state.vel)
        fields = dict(x=pos[0], y=pos[1], u=vel[0], v=vel[1], p=np.asarray(state.p),
                      kind=np.asarray(state.kind), phase=np.asarray(state.phase))
        _append(self.snap_time, [float(state.time)])
        _append(self.snap_step, [int(state.step)])
        for k, ds in self.snap_ds.items():
            _append(ds, fields[k][None, :])
        meta = dict(n_left=int(state.n_left), cell_capacity=grid.cell_capacity, max_neighbors=grid.max_neighbors)
        for k, ds in self.snap_meta.items():
            _append(ds, [meta[k]])
        self.f.flush()

    def close(self, status: str, **final_attrs: Any) -> None:
        """Close the SWMR file, then reopen it to record the final status and attributes."""
        self.f.close()
        with h5py.File(self.path, "r+") as f:
            f.attrs["status"] = status
            for k, v in final_attrs.items():
                f.attrs[k] = v


def read(path: str | os.PathLike) -> dict[str, Any]:
    """Read a run file into plain dicts of NumPy arrays: ``attrs``, ``probes``, ``solver``, ``snapshots``."""
    with h5py.File(path, "r", swmr=True) as f:
        out: dict[str, Any] = {"attrs": {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}}
        out["probes"] = {name: {k: g[k][()] for k in g} for name, g in f["probes"].items()}
        out["phases"] = {name: {k: g[k][()] for k in g} for name, g in f["phases"].items()}
        out["bodies"] = {name: {k: g[k][()] for k in g} for name, g in f["bodies"].items()} if "bodies" in f else {}
        out["solver"] = {k: f["solver"][k][()] for k in f["solver"]}
        out["snapshots"] = {k: f["snapshots"][k][()] for k in f["snapshots"]}
    return out


def last_snapshot(path: str | os.PathLike) -> dict[str, Any]:
    """The last particle snapshot of a run file, with the configuration and the neighbour capacities."""
    with h5py.File(path, "r", swmr=True) as f:
        snap = f["snapshots"]
        k = snap["time"].shape[0] - 1
        if k < 0:
            raise ValueError(f"{path}: no snapshot to resume from")
        out = {name: snap[name][k] for name in SNAPSHOT_FIELDS + SNAPSHOT_META + ("time", "step")}
        out["config"] = f.attrs["config"]
        out["status"] = f.attrs["status"]
    return out
