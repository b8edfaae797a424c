"""The on-disk cache of compiled chunks (``jcmps.compile_cache``): where it lives, that an exported chunk gives the
same run bit for bit as the traced one, that it is found again after the in-memory caches are gone, and that a
damaged file is replaced rather than trusted."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import jax
import numpy as np

from jcmps import compile_cache, driver
from jcmps.simulation import Simulation, load_config

SCENE = ("hydrostatic", ["l0=0.05", "run.t_end=0.05", "run.chunk_steps=10", "run.progress=false"])


def _cache_folder_of_a_fresh_process(env_value: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env.pop("JCMPS_COMPILE_CACHE", None)
    if env_value is not None:
        env["JCMPS_COMPILE_CACHE"] = env_value
    code = "import jax, jcmps; print(jax.config.jax_compilation_cache_dir)"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_import_turns_the_cache_on_where_the_environment_says(tmp_path, monkeypatch):
    """In the folder the environment names, in the subfolder of this processor's model (XLA:CPU code built for
    another CPU model must not be loaded here)."""
    tag = compile_cache.machine_tag()
    assert tag.startswith("cpu-") and len(tag) == 16 and tag == compile_cache.machine_tag()
    assert _cache_folder_of_a_fresh_process(str(tmp_path / "here")) == str(tmp_path / "here" / tag)
    assert (tmp_path / "here" / tag).is_dir()
    # JCMPS_COMPILE_CACHE=off: the early return of enable(), read here without a second process
    monkeypatch.setenv("JCMPS_COMPILE_CACHE", "off")
    folder = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        assert compile_cache.enable() is None and jax.config.jax_compilation_cache_dir is None
    finally:
        jax.config.update("jax_compilation_cache_dir", folder)


def _run():
    sim = Simulation(load_config(*SCENE))
    return sim, sim.run()


def test_an_exported_chunk_runs_exactly_like_the_traced_one_and_is_found_again(monkeypatch):
    folder = compile_cache.programs_folder()
    assert folder is not None  # the test session's cache (tests/conftest.py)
    sim, exported = _run()
    with monkeypatch.context() as m:
        m.setattr(driver, "chunk_program", lambda *a: None)  # the driver traces run_chunk itself
        _, traced = _run()
    for field in ("time", "probes", "cg_iters", "max_speed"):
        np.testing.assert_array_equal(getattr(exported.records, field), getattr(traced.records, field))
    # the run ends at t_end, so its chunks are the masked ones (n_active, t_stop: jcmps.integrate.run_chunk)
    key = compile_cache.program_key(sim.model, 10, (sim.state, sim.physics, np.int32(10), np.float64(0.05)))
    path = folder / f"{key}.jaxexport"
    assert path.exists()

    # a new process would find it: without the in-memory programs it is read from the file, unchanged
    compile_cache._LOADED.clear()
    jax.clear_caches()
    stamp = path.stat().st_mtime_ns
    _, again = _run()
    assert path.stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(again.records.probes, traced.records.probes)

    # a damaged file is exported again and replaced
    path.write_bytes(b"not a program")
    compile_cache._LOADED.clear()
    _, repaired = _run()
    np.testing.assert_array_equal(repaired.records.probes, traced.records.probes)
    assert path.read_bytes() != b"not a program"


def test_the_key_changes_with_whatever_shapes_the_program():
    sim = Simulation(load_config(*SCENE))
    args = (sim.state, sim.physics)
    key = compile_cache.program_key(sim.model, 10, args)
    assert key == compile_cache.program_key(sim.model, 10, args)
    assert key != compile_cache.program_key(sim.model, 11, args)
    other = dataclasses.replace(sim.model, scheme=dataclasses.replace(sim.model.scheme, ecs=not sim.model.scheme.ecs))
    assert key != compile_cache.program_key(other, 10, args)
    masked = args + (np.int32(10), np.float64(1.0))
    assert key != compile_cache.program_key(sim.model, 10, masked)
