"""jcmps beside the compiled MPS peer on the peer's own dam break: time loop and whole run, one after the other.

Usage::

    python3 benchmarks/peer_timing.py [--l0 0.01 0.005 0.0025] [--t-end 1.0 1.0 0.1] [--repeats 1]
                                      [--peer-command "/path/run_case.sh {l0} {t_end}"] [--set key=value ...]

For each spacing, jcmps runs the peer's dam break (``benchmarks/peer_case.py``: its geometry and fixed Δt) to
``--t-end`` through ``Simulation.run`` with its default scheme, in a fresh process each time (so the compile is
cold unless the compilation cache is warm: set ``JCMPS_COMPILE_CACHE=off`` for a cold one). Then, if
``--peer-command`` is given, the peer runs the same case: the command (``{l0}`` and ``{t_end}`` filled in) must
print one JSON object with ``wall_s`` and ``steps`` on its last line of output. The peer is not part of jcmps:
build it outside the repository (MPS-Basic, MIT, ``../shared/peers``). The two alternate per spacing and repeat,
so that both see the machine in the same state; compare ratios, not times across days.

One JSON line per run: ``code`` (jcmps or peer), ``l0``, ``particles``, ``steps``, ``wall_s`` (the whole run:
for jcmps the ``Simulation.run`` call, compile included, not the import or scene set-up), for jcmps also
``loop_s`` (every chunk but the first, which holds the compile), ``first_chunk_s``, ``loop_ms_per_step`` and the
mean CG iterations. After the runs, one summary line per spacing: ``loop_ratio`` = jcmps loop ms per step / peer
ms per step (issue 28 asks for at most 0.5) and ``all_in_ratio`` = jcmps whole run / peer whole run (at most 1 at
l0 = 0.01), each from the best of the repeats.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

JCMPS_RUN = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, {here!r})
from jcmps.simulation import Simulation, load_config
from peer_case import peer_overrides
sim = Simulation(load_config("dam_break", peer_overrides({l0!r}, {t_end!r}) + {sets!r}))
t = time.perf_counter()
res = sim.run()
wall = time.perf_counter() - t
w, n = res.chunk_wall_s, len(res.records.time)
first = len(res.records.time) if len(w) == 1 else sim.config.run.chunk_steps
loop = sum(w[1:])
print(json.dumps({{"code": "jcmps", "l0": {l0!r}, "particles": sim.n_particles, "steps": n, "wall_s": round(wall, 3),
                  "first_chunk_s": round(w[0], 3), "loop_s": round(loop, 3),
                  "loop_ms_per_step": round(1e3 * loop / max(n - first, 1), 3) if len(w) > 1 else None,
                  "cg_iters_mean": round(float(np.mean(res.records.cg_iters)), 2), "status": res.status}}))
"""


def last_json(text: str) -> dict:
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"no JSON line in the output:\n{text[-2000:]}")


def run_jcmps(l0: float, t_end: float, sets: list[str]) -> dict:
    code = JCMPS_RUN.format(here=HERE, l0=l0, t_end=t_end, sets=sets)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode:
        raise RuntimeError(f"jcmps run failed:\n{out.stderr[-3000:]}")
    return last_json(out.stdout)


def run_peer(template: str, l0: float, t_end: float) -> dict:
    out = subprocess.run(template.format(l0=l0, t_end=t_end), shell=True, capture_output=True, text=True)
    if out.returncode:
        raise RuntimeError(f"peer run failed ({template}):\n{out.stderr[-3000:]}")
    row = last_json(out.stdout)
    row = {"code": "peer", "l0": l0, **{k: v for k, v in row.items() if k not in ("code", "l0")}}
    row["ms_per_step"] = round(1e3 * row["wall_s"] / row["steps"], 3)
    return row


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--l0", type=float, nargs="+", default=[0.01, 0.005, 0.0025])
    ap.add_argument("--t-end", type=float, nargs="+", default=None,
                    help="end time per spacing [s] (default 1.0, and 0.1 = the first 1 000 steps at 0.0025)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--peer-command", default=None, help="shell command template with {l0} and {t_end}")
    ap.add_argument("--set", action="append", default=[], help="jcmps configuration override (repeatable)")
    args = ap.parse_args(argv)
    t_ends = args.t_end or [0.1 if l0 <= 0.0025 + 1e-12 else 1.0 for l0 in args.l0]
    if len(t_ends) != len(args.l0):
        ap.error("--t-end needs one value per --l0")
    rows: dict[float, dict[str, list[dict]]] = {}
    for _ in range(args.repeats):
        for l0, t_end in zip(args.l0, t_ends):
            print(f"[peer_timing] l0 = {l0} m to t = {t_end} s", file=sys.stderr, flush=True)
            mine = run_jcmps(l0, t_end, args.set)
            print(json.dumps(mine), flush=True)
            rows.setdefault(l0, {"jcmps": [], "peer": []})["jcmps"].append(mine)
            if args.peer_command:
                peer = run_peer(args.peer_command, l0, t_end)
                print(json.dumps(peer), flush=True)
                rows[l0]["peer"].append(peer)
    for l0, r in rows.items():
        if not r["peer"]:
            continue
        mine = min(r["jcmps"], key=lambda x: x["wall_s"])
        loop = min((x["loop_ms_per_step"] for x in r["jcmps"] if x["loop_ms_per_step"]), default=None)
        peer = min(r["peer"], key=lambda x: x["wall_s"])
        print(json.dumps({"summary": True, "l0": l0, "jcmps_loop_ms_per_step": loop,
                          "peer_ms_per_step": peer["ms_per_step"],
                          "loop_ratio": round(loop / peer["ms_per_step"], 3) if loop else None,
                          "all_in_ratio": round(mine["wall_s"] / peer["wall_s"], 3)}), flush=True)


if __name__ == "__main__":
    main()
