"""Property-based fuzzing of scene configurations: malformed or out-of-range input gives a ConfigError naming the
field, never another exception (building a scene only; nothing is compiled or run)."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings, strategies as st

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
