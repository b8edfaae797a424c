"""The wedge-entry face pressure as a similarity profile, against Wagner's composite solution.

Runs one constant-speed entry of ``jcmps validate wedge_wagner`` (``validate.wedge_run``: gravity off,
c_l = 50 m/s, up to 0.8 t_chine, 10 mm face taps at 0.20, 0.25, ..., 0.80 of the half-width b) and prints its two
readings of C_pmax:

* **time maxima** (the validation's C_pmax): each tap's signal averaged over the time Wagner's contact point takes
  to cross it (10 mm / ċ), its largest value; the mean over the taps at 0.25, 0.5 and 0.75 b, over the ten up
  to 0.65 b (``cp_max_profile_taps``, whose peaks all pass before 0.8 t_chine) and over all 13
  (``cp_time_max_all_taps``): whether the three are typical;
* **similarity profile**: in a similarity flow p/(½ρV²) = f(ξ), ξ = x / (ċ t), the same at every time, so each
  tap's averaged signal is one sample of f (through its footprint). Each is put on a common ξ grid (the range
  every tap up to 0.65 b covers before 0.8 t_chine, ξ ≥ 0.82) and averaged over the taps; its maximum, where it
  lies, and the taps' spread there. The maximum does not depend on the scale of ξ (ċ), only on the flow being
  self-similar.

Both are also evaluated on Wagner's composite pressure through the same taps, read the same way. Prints one JSON
object; ``--out`` writes a PNG of the profile, each tap's trace and the composite's (``plotting.wedge_profile``).

Usage::

    PYTHONPATH=. python3 benchmarks/wedge_profile.py [--deadrise 30] [--l0 0.005] [--out wedge_profile.png]
        [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from jcmps import plotting
from jcmps.validate import wedge_run

KEYS = ("deadrise", "l0", "n_particles", "steps", "run_wall_s", "cp_ref", "cp_max", "cp_rel_error",
        "cp_profile_max", "cp_profile_xi", "cp_profile_tap_spread", "cp_profile_composite_max",
        "cp_profile_composite_xi", "cp_profile_rel_error", "profile_taps", "profile_xi_from",
        "cp_max_profile_taps", "cp_rel_error_profile_taps", "position", "cp_taps_all")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--deadrise", type=float, default=30.0)
    ap.add_argument("--l0", type=float, default=0.005)
    ap.add_argument("--out", default=None, help="PNG of the profile")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override after the validation's own (repeatable), e.g. --set cs=100")
    args = ap.parse_args()
    r = wedge_run(args.deadrise, args.l0, args.set)
    out = {key: r[key] for key in KEYS} | {"overrides": args.set}
    out["cp_max_composite"] = float(np.mean(r["cp_taps_wagner_composite"]))
    out["cp_time_max_all_taps"] = float(np.mean(list(r["cp_taps_all"].values())))
    print(json.dumps(out))
    if args.out:
        plotting.wedge_profile(r, args.out)


if __name__ == "__main__":
    main()
