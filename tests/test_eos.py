"""The gas equations of state (``jcmps.eos``): κ = dε/dp of the adiabat, the no-escape energy bounds, the adiabatic
piston's period, and the gradient with respect to γ through a rollout."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcmps import eos, neighbors, operators as ops, validate
from jcmps.config import ConfigError
from jcmps.differentiable import Rollout, fd_check
from jcmps.simulation import Simulation, load_config

P_ATM, GAMMA = 101325.0, 1.4


def test_adiabatic_compressibility_is_the_derivative_of_its_strain():
    """κ(p) = dε/dp of ε(p) = (1 + p/p_atm)^{1/γ} − 1, and 1/(γ p_atm) at rest; ε(p) inverts p = p_atm((1+ε)^γ − 1)."""
    p = jnp.array([-5e4, -1e3, 0.0, 2e4, 3e5])
    d = jax.vmap(jax.grad(lambda q: eos.adiabatic_strain(q, GAMMA, P_ATM)))(p)
    np.testing.assert_allclose(eos.adiabatic_compressibility(p, GAMMA, P_ATM), d, rtol=1e-12)
    assert float(eos.adiabatic_compressibility(0.0, GAMMA, P_ATM)) == pytest.approx(1 / (GAMMA * P_ATM), rel=1e-14)
    eps = eos.adiabatic_strain(p, GAMMA, P_ATM)
    np.testing.assert_allclose(P_ATM * ((1 + eps) ** GAMMA - 1), p, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("gamma,stiffness", [(0.0, GAMMA * P_ATM), (GAMMA, P_ATM), (1.0, P_ATM)])
def test_no_escape_bound_stores_the_kinetic_energy(gamma, stiffness):
    """E(e0/e_min) = ½ M V²; at small V the small-strain amplitude V √(K M / e0) (K = ρ c² = γ p_atm)."""
    mass, e0 = 100.0, 0.05  # a 0.1 m water column on a 5 cm layer
    for v in (0.05, 1.0, 10.0, 30.0):
        e_min, p = eos.no_escape_bound(mass, v, e0, gamma, stiffness)
        assert 0 < e_min < e0
        assert eos.layer_energy(e0 / e_min, e0, gamma, stiffness) == pytest.approx(0.5 * mass * v**2, rel=1e-9)
        assert p == pytest.approx(eos.layer_pressure(e0 / e_min, gamma, stiffness), rel=1e-12)
    k = stiffness if gamma == 0 else gamma * stiffness
    small = eos.no_escape_bound(mass, 0.01, e0, gamma, stiffness)[1]
    assert small == pytest.approx(0.01 * math.sqrt(k * mass / e0), rel=2e-3)


def test_the_adiabat_stops_a_fast_column_higher_than_the_linear_gas():
    """At 10 m/s on the piston's layer the adiabat holds 0.5 MPa at e_min ≈ e0/3.7 (hand calculation); the linear
    EOS of the same sound speed stores energy more slowly and lets the layer close further."""
    e_a, p_a = eos.no_escape_bound(100.0, 10.0, 0.05, GAMMA, P_ATM)
    e_l, p_l = eos.no_escape_bound(100.0, 10.0, 0.05, 0.0, GAMMA * P_ATM)
    assert 0.05 / e_a == pytest.approx(3.7, rel=0.03) and p_a == pytest.approx(5.3e5, rel=0.05)
    assert p_a > p_l and e_l < e_a


def test_adiabatic_piston_period():
    """The adiabatic piston (γ = 1.4) oscillates at ω² = γ p_atm / (ρ_l h e0) to within 3 % at e0/l0 = 5."""
    row, _ = validate.piston_resolution(0.01, ["gamma_gas=1.4"], t_end=0.08)
    prm_ref = 2 * math.pi / math.sqrt(GAMMA * P_ATM / (1000.0 * 0.1 * 0.05))
    assert row["period_ref_s"] == pytest.approx(prm_ref, rel=1e-12)
    assert row["rel_error"] < 0.03, row


@pytest.mark.slow
def test_small_adiabatic_oscillation_is_the_linear_one():
    """A small oscillation (strain 1e-4) matches the linear gas of the same sound speed step by step to 1 %."""
    _, (t, p) = validate.piston_resolution(0.01, ["gamma_gas=1.4"], t_end=0.08)
    c = math.sqrt(GAMMA * P_ATM / 1.2)
    _, (t_lin, p_lin) = validate.piston_resolution(0.01, [f"cs_gas={c!r}"], t_end=0.08)
    assert len(t_lin) == len(t)
    assert np.max(np.abs(p - p_lin)) < 0.01 * np.max(np.abs(p_lin))


@pytest.mark.slow  # 70 s on 2 cores; the default tier checks cs_gas's gradient through the same piston
def test_gradient_wrt_gamma_matches_finite_differences():
    """d(loss)/dγ through 40 steps of the adiabatic piston struck at 0.3 m/s (a strain of a few per cent, where the
    adiabat and its linearisation differ) against central differences."""
    sim = Simulation(load_config("piston", ["l0=0.01", "v0=0.3", "gamma_gas=1.4", "solver.tol=1e-12",
                                            "solver.density_tol=0", "run.progress=false"]))
    ro = Rollout(sim, 40, ["gamma_gas"])
    vals = ro.base_values()
    assert vals["gamma_gas"] == pytest.approx(1.4)

    def loss(o):
        return jnp.mean(o.probes[:, 0] ** 2) / 1e6

    r = fd_check(ro, loss, vals, "gamma_gas")
    assert r["fd_consistency"] < 1e-4, r
    assert r["rel_error"] <= 1e-4, r
    assert r["grad"] != 0.0, r


def test_gamma_needs_an_adiabatic_scene():
    sim = Simulation(load_config("piston", ["l0=0.01", "run.progress=false"]))
    with pytest.raises(ConfigError, match="gamma_gas"):
        Rollout(sim, 5, ["gamma_gas"])
    with pytest.raises(ConfigError, match="gamma"):
        Simulation(load_config("piston", ["l0=0.01", "gamma_gas=-1"]))



@pytest.mark.parametrize("over", [[], ["gamma_gas=1.4"]])
def test_the_pile_up_check_reads_a_gas_against_its_eos_density(over):
    """n_ref/n0 = 1 + ε(p)/s on gas particles (a gas squeezed by its pressure is not piled up); on the other
    particles 1 + ε̄/s with ε̄ the kernel mean of their neighbours' strain: 1 far from the gas, between 1 and the
    gas's value on the liquid's first rows above it."""
    from types import SimpleNamespace

    from jcmps.step import particle_masks, reference_density_ratio

    sim = Simulation(load_config("piston", ["l0=0.01", "run.progress=false", *over]))
    s, model, phys = sim.state, sim.model, sim.physics
    m = particle_masks(s, model)
    kappa_lin = 1.0 / (phys.rho[s.phase] * phys.cs[s.phase] ** 2)
    p = jnp.full(s.p.shape, 5e4)
    kappa0 = eos.compressibility(kappa_lin, p, s.phase, phys, model.adiabatic)
    pairs = ops.pair_geometry(s.pos, neighbors.build(s.pos, m.active, model.grid, model.re_max).idx)
    ctx = SimpleNamespace(masks=m, kappa0=kappa0, pairs=pairs)
    ratio = np.asarray(reference_density_ratio(p, ctx, s, phys, model))
    gas = np.asarray(m.gas)
    eps = (1 + 5e4 / P_ATM) ** (1 / GAMMA) - 1 if over else 5e4 / (1.2 * 340.0**2)
    np.testing.assert_allclose(ratio[gas], 1 + eps / model.hs_scale, rtol=1e-12)
    assert 1 + eps / model.hs_scale > 1.3
    liquid = np.asarray(m.fluid) & ~gas
    y, gas_top = np.asarray(s.pos[1]), float(np.asarray(s.pos[1])[gas].max())
    far = liquid & (y > gas_top + model.re_n + 1e-9)  # re_n in metres
    near = liquid & (y < gas_top + 1.01 * model.l0)
    assert far.any() and near.any() and np.all(ratio[far] == 1.0)
    assert np.all((ratio[near] > 1.0) & (ratio[near] < 1 + eps / model.hs_scale))
