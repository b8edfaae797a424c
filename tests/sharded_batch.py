"""Run one small sweep as a sharded batch and member by member; print one JSON line comparing them.

Run by ``tests/test_batch.py`` in a subprocess with ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` (the
flag must be set before jax is imported). Usage: ``python tests/sharded_batch.py SWEEP.toml OUTDIR``.
"""

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's jcmps, not an installed one

import jax  # noqa: E402
import jcmps  # noqa: F401,E402  (float64)
from jcmps import batch  # noqa: E402

FIELDS = ("time", "probes", "regions", "cg_iters", "residual", "max_speed", "kinetic_energy", "p_max")


def rel_diff(a, b) -> float:
    """max |a − b| / max(|b|, tiny) over an array (inf if the shapes differ)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        return float("inf")
    if a.size == 0:
        return 0.0
    scale = max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(a - b))) / scale


def main(sweep_file: str, out: str) -> None:
    sweep = batch.load_sweep(sweep_file)
    t = batch.TRACES
    res = batch.run_sweep(sweep, out=Path(out) / "batch")
    traces = batch.TRACES - t
    ref = batch.run_sequential(sweep, out=Path(out) / "sequential")
    members = []
    for m, a, b in zip(sweep.members, res.results, ref.results):
        n = min(a.state.capacity, b.state.capacity)
        diffs = {f: rel_diff(getattr(a.records, f), getattr(b.records, f)) for f in FIELDS}
        diffs["final_pos"] = rel_diff(np.asarray(a.state.pos)[:, :n], np.asarray(b.state.pos)[:, :n])
        diffs["final_p"] = rel_diff(np.asarray(a.state.p)[:n], np.asarray(b.state.p)[:n])
        members.append({"index": m.index, "values": m.values, "status": a.status, "ref_status": b.status,
                        "message": a.message, "ref_message": b.message, "steps": int(len(a.records.time)),
                        "ref_steps": int(len(b.records.time)), "max_rel_diff": max(diffs.values()), "diffs": diffs})
    print(json.dumps({"devices": len(jax.devices()), "summary": res.summary(), "traces": traces,
                      "members": members}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
