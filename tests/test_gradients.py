"""Gradients through whole rollouts against central finite differences (float64, PPE tolerance 1e-12).

Every check also compares the finite difference at h and h/4 (``fd_consistency``): a free-surface flag, gas ECS
band membership or neighbour that flipped inside ±h would make them disagree, so agreement shows the check is
made on one smooth branch.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jcmps.differentiable import GradientError, Rollout, fd_check
from jcmps.probes import Probe
from jcmps.simulation import Simulation, load_config


@pytest.fixture(scope="module")
def piston():
    sim = Simulation(load_config("piston", ["l0=0.01", "solver.tol=1e-12", "solver.density_tol=0", "run.progress=false"]))
    assert sim.config.scheme.ecs and sim.config.scheme.multiphase
    ro = Rollout(sim, 60, ["cs_gas", "ecs_min", "ecs_max", "cs_liquid", "nu_liquid", "initial_speed"])
    vals = ro.base_values()
    # the bounds are (0, 0) by default; move off the edge so that ±h stays inside the admissible range. Gas
    # particles cross the band edge as δ moves: at δ_min = 1e-3 one does within ±4e-6 (not within ±1e-6), hence
    # the step 1e-6 for the bounds
    vals.update(ecs_min=1e-3, ecs_max=1e-3)
    return ro, vals


def gas_loss(o):
    """Mean square of the gas pressure at mid-height [in (100 Pa)²]."""
    return jnp.mean(o.probes[:, 0] ** 2) / 1e4


# the default tier checks one parameter of each kind (gas EOS, ECS band, initial state); the others, the slow tier
@pytest.mark.parametrize("param,step", [("cs_gas", None), pytest.param("ecs_min", 1e-6, marks=pytest.mark.slow),
                                        ("ecs_max", 1e-6), pytest.param("cs_liquid", None, marks=pytest.mark.slow),
                                        pytest.param("nu_liquid", None, marks=pytest.mark.slow),
                                        ("initial_speed", None)])
def test_piston_gradients_match_finite_differences(piston, param, step):
    ro, vals = piston
    r = fd_check(ro, gas_loss, vals, param, abs_step=step)
    assert r["fd_consistency"] < 1e-4, r  # no piecewise-constant decision flipped within ±h
    assert r["rel_error"] <= 1e-4, r
    # not vacuous: a non-zero derivative, resolved by the finite difference (its two steps agree, above)
    assert r["grad"] != 0.0 and r["fd"] != 0.0, r


def test_piston_gradient_through_dynamic_stabilisation_and_the_phase_source(piston):
    """The liquid–gas candidate scheme (DS at the gas's EOS spacing, liquid rows measuring their own phase, the gas
    band of each particle's own pressure): d(loss)/d(cs_gas) through 60 steps matches central differences, and
    the scheme changes the rollout (the loss differs from the default scheme's)."""
    over = ["l0=0.01", "solver.tol=1e-12", "solver.density_tol=0", "run.progress=false",
            "scheme.dynamic_stabilisation=true", "scheme.interface_source=phase", "scheme.gas_ecs_band=self"]
    ro = Rollout(Simulation(load_config("piston", over)), 60, ["cs_gas"])
    vals = ro.base_values()
    r = fd_check(ro, gas_loss, vals, "cs_gas")
    assert r["fd_consistency"] < 1e-4 and r["rel_error"] <= 1e-4 and r["grad"] != 0.0, r
    default_ro, _ = piston
    default_loss = float(gas_loss(default_ro.forward(default_ro.base_values())))  # same parameters, default scheme
    assert abs(float(gas_loss(ro.forward(vals))) / default_loss - 1) > 1e-3


def test_ecs_band_is_active_in_the_piston_rollout(piston):
    """The bounds matter only where gas particles leave the band: their derivative must be clearly non-zero."""
    ro, vals = piston
    _, g = ro.value_and_grad(gas_loss, vals)
    loss = float(gas_loss(ro.forward(vals)))
    # relative sensitivity d ln L / d delta, well above round-off
    assert abs(g["ecs_max"]) / loss > 1e-3 and abs(g["ecs_min"]) / loss > 1e-5


@pytest.mark.slow
def test_checkpointing_does_not_change_the_gradient(piston):
    ro, vals = piston
    # the default chunk divides the rollout (differentiable.default_chunk): 60 steps as whole chunks
    assert 1 < ro.checkpoint < 60 and 60 % ro.checkpoint == 0
    ref_val, ref = Rollout(ro.sim, 60, ro.params, checkpoint=0).value_and_grad(gas_loss, vals)
    val, g = ro.value_and_grad(gas_loss, vals)
    assert val == pytest.approx(ref_val, rel=1e-12)
    for k in ro.params:
        assert g[k] == pytest.approx(ref[k], rel=1e-9), k


@pytest.mark.slow
def test_non_finite_gradient_names_the_parameter(piston):
    ro, vals = piston
    with pytest.raises(GradientError, match="cs_gas"):
        ro.value_and_grad(lambda o: jnp.sqrt(0.0 * jnp.mean(o.probes[:, 0])), vals)  # d sqrt(0) = inf · 0


def test_dam_break_gradient_wrt_liquid_sound_speed():
    """A weakly compressible liquid (artificial Cs = 50 m/s: κ on the PPE diagonal), 50 steps of a dam break."""
    sim = Simulation(load_config("dam_break", ["l0=0.02", "column_width=0.3", "tank_width=0.6", "tank_height=0.4",
                                               "cs=50", "solver.tol=1e-12", "solver.density_tol=0", "run.progress=false"]))
    ro = Rollout(sim, 50, ["cs_liquid"], probes=(Probe("column_bottom", 0.15, 0.0, 0.04),))
    vals = ro.base_values()
    assert vals["cs_liquid"] == 50.0

    def loss(o):
        return jnp.mean((o.probes[:, -1] / 1e3) ** 2)

    p = np.asarray(ro.forward(vals).probes[:, -1])
    assert p.max() > 1e3  # the probe sees the column's pressure
    r = fd_check(ro, loss, vals, "cs_liquid")
    assert r["fd_consistency"] < 1e-4, r
    assert r["rel_error"] <= 1e-4, r
    assert r["grad"] != 0.0


@pytest.mark.slow
def test_wedge_force_gradient_wrt_liquid_sound_speed():
    """A body force history is differentiable too: the mean vertical force on a wedge entering a weakly
    compressible liquid (Cs = 50 m/s), 40 steps, against central finite differences."""
    sim = Simulation(load_config("wedge_entry", ["l0=0.015", "cs=50", "gravity=0", "solver.tol=1e-12", "solver.density_tol=0",
                                                 "run.progress=false"]))
    ro = Rollout(sim, 40, ["cs_liquid", "rho_liquid"])
    vals = ro.base_values()

    def loss(o):
        return jnp.mean(o.body_force[:, 0, 1]) / 100.0

    assert float(loss(ro.forward(vals))) > 0  # the water pushes back on the wedge
    for param in ("cs_liquid", "rho_liquid"):
        r = fd_check(ro, loss, vals, param)
        assert r["fd_consistency"] < 1e-4, r
        assert r["rel_error"] <= 1e-4, r
        assert r["grad"] != 0.0, r
