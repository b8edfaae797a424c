"""HDF5 output: written chunk by chunk in SWMR mode, so a file is readable while a run goes on and after a crash.

Layout of ``FILE.h5``:

* root attributes: ``config`` (the fully resolved configuration as TOML text), ``version``, ``scene``, ``dt``,
  ``l0``, ``n_particles``, ``status`` (``"running"`` until the run ends, then ``"complete"`` or ``"failed"``),
  and at the end ``steps``, ``wall_s``, ``message``.
* ``probes/<name>/time``, ``probes/<name>/pressure`` [s, Pa] for every pressure sensor;
  ``probes/front/time``, ``probes/front/x`` [s, m] for the surge front.
* ``probes/<region>/{time, pressure, area}`` for every region probe (a gas pocket: mean pressure, area [m²]).
* ``phases/<phase>/{time, area}``: the area (2D volume) of each phase.
* ``solver/{time, cg_iters, residual, initial_residual, converged, n_fluid, mean_n_ratio, max_speed}`` per step.
* ``snapshots/{time, step}`` (S,) and ``snapshots/{x, y, u, v, p, kind, phase}`` (S, N) at the output interval.

All datasets are created up front with an unlimited first axis, then SWMR mode is switched on; each chunk is
appended and flushed. A killed run leaves ``status = "running"``, i.e. partial, with every completed chunk.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

SOLVER_FIELDS = ("cg_iters", "residual", "initial_residual", "converged", "n_fluid", "mean_n_ratio", "max_speed")
SNAPSHOT_FIELDS = ("x", "y", "u", "v", "p", "kind", "phase")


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
                 region_names: list[str] = (), phase_names: list[str] = ()):
        self.path = Path(path)
        if self.path.parent and not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = h5py.File(self.path, "w", libver="latest")
        for k, v in attrs.items():
            self.f.attrs[k] = v
        self.f.attrs["status"] = "running"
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
            self.region_ds[name] = (_series(g, "time"), _series(g, "pressure"), _series(g, "area"))
        self.phase_names = list(phase_names)
        phg = self.f.create_group("phases")
        self.phase_ds = {}
        for name in self.phase_names:
            g = phg.create_group(name)
            self.phase_ds[name] = (_series(g, "time"), _series(g, "area"))
        sg = self.f.create_group("solver")
        self.solver_time = _series(sg, "time")
        self.solver_ds = {k: _series(sg, k, np.int64 if k in ("cg_iters", "n_fluid", "converged") else np.float64)
                          for k in SOLVER_FIELDS}
        snap = self.f.create_group("snapshots")
        self.snap_time = _series(snap, "time")
        self.snap_step = _series(snap, "step", np.int64)
        self.snap_ds = {k: _series(snap, k, np.int32 if k in ("kind", "phase") else np.float64, n_particles)
                        for k in SNAPSHOT_FIELDS}
        self.f.swmr_mode = True
        self.f.flush()

    def append_records(self, rec) -> None:
        """Append one chunk of ``StepRecord`` (NumPy arrays with a leading step axis) and flush."""
        t = np.asarray(rec.time)
        for k, name in enumerate(self.probe_names):
            ts, ps = self.probe_ds[name]
            _append(ts, t)
            _append(ps, np.asarray(rec.probes)[:, k])
        for k, name in enumerate(self.region_names):
            ts, ps, ars = self.region_ds[name]
            _append(ts, t)
            _append(ps, np.asarray(rec.regions)[:, k, 0])
            _append(ars, np.asarray(rec.regions)[:, k, 1])
        for k, name in enumerate(self.phase_names):
            ts, ars = self.phase_ds[name]
            _append(ts, t)
            _append(ars, np.asarray(rec.phase_area)[:, k])
        ts, xs = self.probe_ds["front"]
        _append(ts, t)
        _append(xs, rec.front)
        _append(self.solver_time, t)
        for k, ds in self.solver_ds.items():
            _append(ds, np.asarray(getattr(rec, k)).astype(ds.dtype))
        self.f.flush()

    def snapshot(self, state) -> None:
        """Append one particle snapshot and flush."""
        pos = np.asarray(state.pos)
        vel = np.asarray(state.vel)
        fields = dict(x=pos[0], y=pos[1], u=vel[0], v=vel[1], p=np.asarray(state.p),
                      kind=np.asarray(state.kind), phase=np.asarray(state.phase))
        _append(self.snap_time, [float(state.time)])
        _append(self.snap_step, [int(state.step)])
        for k, ds in self.snap_ds.items():
            _append(ds, fields[k][None, :])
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
        out["solver"] = {k: f["solver"][k][()] for k in f["solver"]}
        out["snapshots"] = {k: f["snapshots"][k][()] for k in f["snapshots"]}
    return out
