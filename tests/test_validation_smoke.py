"""A coarse run of every validation case (``jcmps.validate.CASES``), in the default test tier.

Each case runs through ``run_case``, as ``jcmps validate CASE --json`` does, at a coarse spacing and, where the
case allows, a shorter time or fewer runs (``options``), and the physical figures it produces (peak ratios, errors,
periods, force rates, ...) are checked against the values this tier recorded, each with a stated tolerance. A coarse run does not meet the
validation's own criterion, so ``passed`` is not asserted; the figures are what a change to the scheme moves.
The full cases at their validation settings run with ``jcmps validate all`` (results in docs/validation/) and the
``slow`` tests in tests/test_validation.py.

Tolerances: figures of smooth, deterministic flows (hydrostatic level, piston period, acoustic jumps, momentum
balance) are held to a few per cent of their scale; figures read from one splashing or impacting draw (band
fraction, peak pressures, cushioning), which move by tens of per cent when the last digit of a parameter moves
(tests/test_validation.py), are held only to their order of magnitude.

The dam-break cases need the reference data (``$JCMPS_DATA``, else ``../shared/data``): without them they are
skipped, and the skip names the file that was looked for.
"""

from __future__ import annotations

import json
import math

import pytest

from jcmps import data, validate
from jcmps.scenes.tanks import KO_L

# case -> the coarse settings (overrides for run_case, and the l0 series of a convergence case) and the figures:
# {path in the JSON result: (recorded value, absolute tolerance)}
SMOKE: dict[str, dict] = {
    # 382 particles, 0.5 s: the coarse tank settles 3.0 % below rho g H
    "hydrostatic": {
        "overrides": ["l0=0.02", "run.t_end=0.5"],
        "figures": {"value": (0.0303, 0.01), "drift": (0.0029, 0.003), "fluctuation": (0.0120, 0.005),
                    "mean_n_ratio_final": (0.9929, 0.005), "fluid_particles_lost": (0, 0)},
    },
    # L/10, to T = 3.13: the surge front against Koshizuka & Oka's MPS and their experiment
    "dambreak_ko": {
        "overrides": [f"l0={KO_L / 10}"],
        "figures": {"value": (0.0798, 0.02), "rms_vs_experiment": (0.259, 0.05), "t_end_T": (3.13, 0.02)},
    },
    # l0 = 3 cm (608 particles), the full 1.25 s: the surge's arrival at sensor 1 (measured: t* = 2.45) is a
    # robust figure; the peaks and the band fraction are one splashing draw
    "dambreak_lobovsky": {
        "overrides": ["l0=0.03"],
        "figures": {"sensor1.peak_t_star": (2.54, 0.15), "sensor2.peak_t_star": (2.54, 0.2),
                    "sensor1.peak_p_star": (3.87, 3.0), "value": (0.392, 0.2)},
    },
    # e0/l0 = 5 and 10: the period error falls with l0 (1.6 % -> 0.96 %); the pressure amplitude against
    # rho_l h omega v0 (0.95 at e0/l0 = 10; within 10 % at e0/l0 = 20, the slow tier's tests/test_multiphase.py)
    "piston": {
        "resolutions": (0.01, 0.005),
        "figures": {"resolutions.0.rel_error": (0.0161, 0.005), "resolutions.1.rel_error": (0.0096, 0.005),
                    "resolutions.1.period_s": (0.03736, 0.0003), "resolutions.1.gas_area_change": (0.00056, 0.0005),
                    "resolutions.1.amplitude_ratio": (0.948, 0.02), "resolutions.1.converged": (True, None)},
        "checks": {"the period error falls with l0":
                   lambda r: r["resolutions"][1]["rel_error"] < r["resolutions"][0]["rel_error"]},
    },
    # l0 = 5 mm: the pressure behind the acoustic front against rho_g Cs_g V = 408 Pa
    "gas_column": {
        "overrides": ["l0=0.005"],
        "figures": {"value": (0.0009, 0.02), "jump_pa": (407.6, 8.0)},
    },
    # l0 = 2 cm, 0.5 s: bottom pressure above the gas level, interface continuity, phase areas
    "two_layer": {
        "overrides": ["l0=0.02", "run.t_end=0.5"],
        "figures": {"stopped": (None, None), "value": (0.0325, 0.01), "interface_jump": (0.0084, 0.005),
                    "gas_level_drift": (3.9e-5, 1e-3), "area_change.liquid": (0.0036, 0.004),
                    "area_change.gas": (0.0015, 0.003), "max_speed": (0.084, 0.05)},
    },
    # l0 = 1 cm (799 particles): the no-gas acoustic peak is a smooth pulse; the pocket sits on its EOS; the
    # cushioning ratio is one draw (0.5-1.0 at 4 mm, tests/test_validation.py)
    "liquid_impact": {
        "overrides": ["l0=0.01"],
        "figures": {"stopped_no_gas": (None, None), "stopped_gas": (None, None),
                    "peak_ratio_no_gas": (1.008, 0.05), "pocket_eos_rel_error": (0.004, 0.05),
                    "cushion_ratio": (0.19, 0.4)},
    },
    # l0 = 1 cm, 20 deg (the validation adds 30 deg): the force rate between von Karman (0) and Wagner (1), and C_p
    # of the 2 l0 sensors against Zhao & Faltinsen (17.8); the 10 mm taps hold one or two wall particles at this
    # l0, so their C_pmax, the validation's metric, is not held here
    "wedge_wagner": {
        "resolutions": (0.01,),
        "options": {"angles": (20.0,)},
        "figures": {"runs.0.position": (0.794, 0.1), "runs.0.cp_max_2l0_sensors": (17.36, 1.5),
                    "force_between_von_karman_and_wagner": (True, None)},
    },
    # l0 = 1 cm, 3 m/s (the validation adds air at 2 and 4 m/s): in void an acoustic peak (1.37 rho_l c_l V);
    # with air the cushion (gas under the plate) below its no-escape bound; the plate's momentum balance closes
    # to round-off
    "plate_cushion": {
        "overrides": ["l0=0.01"],
        "options": {"speeds": (3.0,)},
        "figures": {"value": (2.5e-14, 1e-10), "runs.0.peak_pa": (4.11e5, 0.7e5),
                    "runs.1.cushion_peak_pa": (4.36e4, 1.5e4), "runs.1.peak_pa": (7.17e4, 4e4),
                    "runs.0.stopped": (None, None), "runs.1.stopped": (None, None)},
        "checks": {
            "every cushion peak below its no-escape bound":
                lambda r: all(x["cushion_peak_pa"] <= x["cushion_bound_pa"] for x in r["runs"] if x["air"]),
            "the air cushions: peak with air below the void peak":
                lambda r: r["runs"][1]["peak_pa"] < r["runs"][0]["peak_pa"],
        },
    },
}


def figure(res: dict, path: str):
    """``res["runs"][3]["position"]`` for the path ``runs.3.position``."""
    v = res
    for key in path.split("."):
        v = v[int(key)] if isinstance(v, list) else v[key]
    return v


def smoke_run(name: str) -> dict:
    spec = SMOKE[name]
    try:
        return validate.run_case(name, list(spec.get("overrides", [])), resolutions=spec.get("resolutions"),
                                 **spec.get("options", {}))
    except data.DataMissing as e:
        pytest.skip(f"reference data missing: {e}")


def test_every_validation_case_has_a_smoke_run():
    assert set(SMOKE) == set(validate.CASES)
    assert all(spec["figures"] for spec in SMOKE.values())


@pytest.mark.parametrize("name", list(SMOKE))
def test_coarse_validation_figures(name):
    res = smoke_run(name)
    assert set(validate.SUMMARY_FIELDS) <= set(res)
    assert res["case"] == name and res["n_particles"] > 0 and res["wall_s"] > 0
    json.dumps(res)  # what jcmps validate --json prints
    got, bad = {}, []
    for path, (recorded, tol) in SMOKE[name]["figures"].items():
        v = figure(res, path)
        got[path] = v
        if isinstance(recorded, bool) or recorded is None:
            ok = v == recorded
        else:
            ok = v is not None and math.isfinite(v) and abs(v - recorded) <= tol
        if not ok:
            bad.append(f"{path} = {v!r}, recorded {recorded!r} +- {tol!r}")
    for what, check in SMOKE[name].get("checks", {}).items():
        if not check(res):
            bad.append(f"not true: {what}")
    assert not bad, f"{name}: " + "; ".join(bad) + f"\nall figures: {got}"


@pytest.mark.parametrize("name", ["dambreak_ko", "dambreak_lobovsky"])
def test_a_case_without_its_reference_data_is_skipped_with_the_reason(name, tmp_path, monkeypatch):
    """``$JCMPS_DATA`` pointing at an empty folder: the case reads its data before it runs, and the smoke test is
    skipped with the missing file in its reason (not failed, not passed)."""
    monkeypatch.setenv("JCMPS_DATA", str(tmp_path))
    monkeypatch.setenv("JCMPS_OFFLINE", "1")
    with pytest.raises(pytest.skip.Exception, match="reference data missing: reference data .dambreak2d_"):
        smoke_run(name)
