"""Property-based fuzzing of scene configurations: malformed or out-of-range input gives a ConfigError naming the
field, never another exception (building a scene only; nothing is compiled or run)."""

from __future__ import annotations

import json
import math
import re

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from jcmps import cli

from jcmps.config import ConfigError
from jcmps.scenes import REGISTRY
from jcmps.simulation import Simulation, load_config

SCALARS = st.one_of(
    st.booleans(),
    st.integers(min_value=-10**6, max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.floats(min_value=-1, max_value=1), max_size=3),
)
KEYS = {
    "params": ["l0", "column_width", "column_height", "tank_width", "depth", "width", "cs", "rho", "nu", "gravity",
               "sensor_heights", "probe_radius", "rho_gas", "cs_gas", "ecs_band_min", "gas_thickness", "bogus"],
    "scheme": ["source", "laplacian", "ecs", "gc", "gradient", "re_n", "re_ppe", "surface_beta", "relaxation",
               "nope"],
    "solver": ["method", "tol", "max_iters", "warm_start"],
    "run": ["t_end", "dt", "courant", "max_courant", "chunk_steps", "output_interval"],
}


@st.composite
def documents(draw):
    names = st.sampled_from(sorted(REGISTRY))
    doc = {"scene": draw(st.one_of(names, st.text(max_size=6))) if draw(st.integers(0, 9)) == 9 else draw(names)}
    for table, keys in KEYS.items():
        if draw(st.booleans()):
            chosen = draw(st.lists(st.sampled_from(keys), max_size=3, unique=True))
            doc[table] = {k: draw(SCALARS) for k in chosen}
    if draw(st.integers(0, 9)) == 9:
        doc[draw(st.text(min_size=1, max_size=5))] = 1
    return doc


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents())
def test_malformed_configurations_raise_named_config_errors(doc):
    try:
        Simulation(load_config(doc))
    except ConfigError as e:
        assert str(e)  # a message naming the problem


# ------------------------------------------------------------------ one defect per document, through the CLI too

POSITIVE = re.compile(r"^(l0|rho.*|cs.*|mass|probe_radius|.*width|.*height|.*thickness|depth|liquid_depth|gap|"
                      r"front_radius|steps_per_period|acoustic_courant|gas_above)$")
NON_NEGATIVE = re.compile(r"^(nu.*)$")
INF_ALLOWED = {"cs", "cs_liquid"}  # an incompressible liquid


def _numeric_params():
    """(scene, parameter) for every float parameter of every built-in scene."""
    out = []
    for name, spec in sorted(REGISTRY.items()):
        for key, default, _ in spec.parameters():
            if isinstance(default, float) and not isinstance(default, bool):
                out.append((name, key))
    return out


NUMERIC = _numeric_params()


def _not_a_number(text: str) -> bool:
    """A numeric text ("1", " 0", "1e3") is a number by design (``--set l0=0.01`` passes text), not a type defect."""
    try:
        float(text)
    except ValueError:
        return True
    return False


@st.composite
def defects(draw):
    """A scene document with exactly one defect, and a text the error message must contain."""
    kind = draw(st.sampled_from(["type", "nonfinite", "sign", "unknown", "table", "choice", "scene"]))
    scene, key = draw(st.sampled_from(NUMERIC))
    doc: dict = {"scene": scene, "run": {"t_end": 1e-3}}
    if kind == "type":
        doc["params"] = {key: draw(st.one_of(st.text(max_size=5).filter(_not_a_number),
                                             st.lists(st.floats(0, 1), max_size=2),
                                             st.dictionaries(st.text(max_size=2), st.integers(), max_size=1)))}
        return doc, f"params.{key}"
    if kind == "nonfinite":
        bad = [math.nan, -math.inf] + ([] if key in INF_ALLOWED else [math.inf])
        doc["params"] = {key: draw(st.sampled_from(bad))}
        return doc, key.replace("_", "[_ ]")
    if kind == "sign":
        if POSITIVE.match(key):
            value = draw(st.one_of(st.just(0.0), st.floats(max_value=-1e-9, min_value=-1e6)))
        elif NON_NEGATIVE.match(key):
            value = draw(st.floats(max_value=-1e-12, min_value=-1e3))
        else:
            return {"scene": scene, "params": {key: "x"}}, f"params.{key}"
        doc["params"] = {key: value}
        return doc, key.replace("_", "[_ ]")
    if kind == "unknown":
        table = draw(st.sampled_from(["params", "scheme", "solver", "run"]))
        bogus = "zz_" + draw(st.text(alphabet="abcdefgh", min_size=1, max_size=6))
        doc.setdefault(table, {})[bogus] = 1.0
        return doc, f"unknown key {table}.{bogus}"
    if kind == "table":
        table = draw(st.sampled_from(["params", "scheme", "solver", "run"]))
        doc[table] = draw(st.one_of(st.integers(), st.text(max_size=3), st.lists(st.integers(), max_size=2)))
        return doc, f"[{table}]"
    if kind == "choice":
        field = draw(st.sampled_from(["scheme.source", "scheme.laplacian", "scheme.gradient", "solver.method"]))
        table, name = field.split(".")
        doc[table] = {name: "zz" + draw(st.text(alphabet="xyz", max_size=4))}
        return doc, field
    doc["scene"] = "zz" + draw(st.text(alphabet="abc_", max_size=6))
    return doc, "unknown scene"


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(defects())
def test_each_defect_gives_the_error_naming_its_field(case):
    doc, needle = case
    with pytest.raises(ConfigError) as e:
        Simulation(load_config(doc))
    assert re.search(needle if "[_ ]" in needle else re.escape(needle), str(e.value)), (needle, str(e.value))


def _toml(doc: dict) -> str:
    """A TOML text of a document (values as TOML literals; nan and inf spelled as TOML spells them)."""
    def lit(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(lit(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {lit(x)}" for k, x in v.items()) + "}"
        return str(v)
    lines = [f"scene = {lit(doc['scene'])}"]
    lines += [f"{k} = {lit(v)}" for k, v in doc.items() if k != "scene" and not isinstance(v, dict)]
    for table, body in doc.items():
        if isinstance(body, dict):
            lines.append(f"[{table}]")
            lines += [f"{json.dumps(k)} = {lit(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                HealthCheck.function_scoped_fixture])
@given(case=defects())
def test_cli_refuses_each_defect_with_exit_2_one_line_and_no_run(case, tmp_path_factory, monkeypatch, capsys):
    doc, _ = case
    path = tmp_path_factory.mktemp("fuzz") / "scene.toml"
    path.write_text(_toml(doc))

    def no_run(*a, **k):
        raise AssertionError("a malformed scene file started a run")

    monkeypatch.setattr(Simulation, "run", no_run)
    code = cli.main(["run", str(path), "--no-progress", "--out", str(path.with_suffix(".h5"))])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("jcmps: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert not path.with_suffix(".h5").exists()
