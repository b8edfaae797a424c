"""Run one small sweep with ``jcmps sweep`` (the batch) and member by member (``batch.run_sequential``); print one
JSON line comparing their run files.

Run by ``tests/test_batch.py`` in a subprocess with ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` (the
flag must be set before jax is imported). Usage: ``python tests/sharded_batch.py SWEEP.toml OUTDIR``.
"""

import contextlib
import io as _io
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's jcmps, not an installed one

import jax  # noqa: E402
from jcmps import batch, cli, io  # noqa: E402

ABSOLUTE = ("residual", "initial_residual")  # relative CG residuals ~1e-9: rounding noise, compared absolutely


def diff(a, b, absolute=False, scale=None) -> float:
    """max |a − b| / max |b| (or / ``scale``, or absolute); inf if the shapes differ."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        return float("inf")
    if a.size == 0:
        return 0.0
    d = float(np.max(np.abs(a - b)))
    if absolute:
        return d
    return d / max(float(np.max(np.abs(b))) if scale is None else scale, 1e-300)


def compare(fa: Path, fb: Path, final: bool) -> dict[str, float]:
    a, b = io.read(fa), io.read(fb)
    out = {}
    for name, g in b["probes"].items():
        for k, v in g.items():
            out[f"probes/{name}/{k}"] = diff(a["probes"][name][k], v)
    # the horizontal momentum of the symmetric piston is rounding noise: scale it by the momentum's magnitude
    mom = max(float(np.max(np.abs(b["solver"][k]))) for k in ("momentum_x", "momentum_y"))
    for k, v in b["solver"].items():
        out[f"solver/{k}"] = diff(a["solver"][k], v, k in ABSOLUTE, mom if k.startswith("momentum") else None)
    rows = [0, -1] if final else [0]
    for k in ("x", "y", "u", "v", "p"):
        n = min(a["snapshots"][k].shape[1], b["snapshots"][k].shape[1])
        out[f"snapshots/{k}"] = max(diff(a["snapshots"][k][r, :n], b["snapshots"][k][r, :n]) for r in rows)
    return out


def main(sweep_file: str, out: str) -> None:
    out = Path(out)
    buf = _io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["sweep", sweep_file, "--out", str(out / "batch")])
    summary = json.loads(buf.getvalue().strip().splitlines()[-1])
    sweep = batch.load_sweep(sweep_file)
    ref = batch.run_sequential(sweep, out=out / "sequential")
    index = json.loads((out / "batch" / "sweep.json").read_text())
    members = []
    for row, r in zip(index["members_table"], ref.results):
        fa, fb = out / "batch" / row["file"], r.path
        d = compare(fa, fb, final=row["status"] == "complete" and r.status == "complete")
        worst = max(d, key=d.get)
        members.append({**row, "ref_status": r.status, "ref_message": r.message,
                        "ref_steps": int(len(r.records.time)), "max_diff": d[worst], "worst": worst})
    print(json.dumps({"rc": rc, "devices": len(jax.devices()), "summary": summary, "members": members}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
