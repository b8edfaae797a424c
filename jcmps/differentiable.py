"""Differentiable rollouts: gradients of run outputs with respect to a scene's float parameters.

A ``Rollout`` turns a configured ``Simulation`` into a pure function

    values (dict name → scalar) ↦ Outputs(time, probes, regions, front, final state, body forces)

built on ``jcmps.integrate.advance`` (one ``jcmps.step.step``), so ``jax.grad`` of any scalar function of the outputs flows through the whole run:

* **Parameters** (``PARAMETERS``): both sound speeds (``cs_liquid``, ``cs_gas``), the gas ECS band widenings
  (``ecs_min``, ``ecs_max`` = δ_min, δ_max), viscosities (``nu_liquid``, ``nu_gas``), densities
  (``rho_liquid``, ``rho_gas``), the gravity magnitude (``gravity``) and the initial speed of the moving fluid
  (``initial_speed``: the scene's initial velocity field scaled so that its largest fluid speed is this value).
  They are written into the traced ``Physics`` pytree and the initial state; Δt stays the configured one.
* **Neighbour lists** are rebuilt inside every step (``jcmps.neighbors.build``). They hold integers, so they carry
  no gradient; the pair geometry is recomputed from the traced positions and the gradient flows through the
  gathers. Their capacities are fixed for a rollout: an overflow is detected after the run and the rollout grows
  them and runs again (``Rollout.forward`` and ``Rollout.value_and_grad`` do this through the same loop as
  ``Simulation``, ``jcmps.driver.fit_capacity``).
* **The PPE** is differentiated implicitly (``jcmps.ppe.solve``: ``lax.custom_linear_solve`` with an adjoint CG
  solve of Âᵀ = Â whose tolerance is relative to the adjoint right-hand side; the forward solve may also stop at
  ``solver.density_tol``). For gradient checks against finite differences use a tight ``solver.tol`` (1e-12) and
  ``solver.density_tol = 0``: an absolute stopping threshold makes the forward solution jump with the parameters.
* **Checkpointing** (``checkpoint=L``): the n steps run as an outer ``lax.scan`` over ⌈n/L⌉ chunks, each chunk an
  inner scan wrapped in ``jax.checkpoint``. The backward pass keeps only the chunk-start states and recomputes one
  chunk at a time, so memory is O(n/L · state + L · step residuals), O(√n) for L ≈ √n (the default), instead of
  O(n · step residuals). ``checkpoint=0`` stores every step. The chunk's recomputation keeps the PPE solutions
  (``jcmps.ppe.SOLUTION_NAME``), so it redoes the operators but not the CG solves.
* **Piecewise-constant decisions** (free-surface flags, which particles are outside the gas ECS band, pressure
  clipping, neighbour membership r < re) have zero derivative: the gradient is that of the branch taken. A finite
  difference agrees with it only if no decision flips between ±h; ``fd_check`` compares two step sizes to show it.

A non-finite gradient is an error (``GradientError``) naming the parameter, never returned as NaN.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .config import ConfigError
from .particles import FLUID, Physics, State
from .probes import Probe, RegionProbe
from .simulation import Simulation
from . import ppe
from .driver import NeighbourUsage, fit_capacity
from .integrate import advance


class GradientError(RuntimeError):
    """A gradient that is not finite (or a rollout whose forward run failed), naming the parameter or step."""


class Outputs(NamedTuple):
    """What a rollout returns: per-step time (n,), probe pressures (n, n_probes), region values (n, n_regions, 4)
    (mean pressure, area, count, volume-weighted mean pressure), surge front (n,), the final state,
    non-differentiable diagnostics, and the fluid force on each rigid body (n, n_bodies, 2)."""

    time: jax.Array
    probes: jax.Array
    regions: jax.Array
    front: jax.Array
    final: State
    diagnostics: dict[str, jax.Array]
    body_force: jax.Array | None = None


@dataclass(frozen=True)
class ParameterSpec:
    """A differentiable parameter: its name, unit and where it enters (``kind`` and phase selector)."""

    name: str
    unit: str
    doc: str


PARAMETERS: dict[str, ParameterSpec] = {
    "cs_liquid": ParameterSpec("cs_liquid", "m/s", "sound speed of the liquid phase (the first non-gas phase)"),
    "cs_gas": ParameterSpec("cs_gas", "m/s", "sound speed of the gas phase (the first gas phase)"),
    "gamma_gas": ParameterSpec("gamma_gas", "-", "adiabatic exponent of the gas (a scene with params.gamma_gas > 0)"),
    "nu_liquid": ParameterSpec("nu_liquid", "m^2/s", "kinematic viscosity of the liquid phase"),
    "nu_gas": ParameterSpec("nu_gas", "m^2/s", "kinematic viscosity of the gas phase"),
    "rho_liquid": ParameterSpec("rho_liquid", "kg/m^3", "reference density of the liquid phase"),
    "rho_gas": ParameterSpec("rho_gas", "kg/m^3", "reference density of the gas phase"),
    "ecs_min": ParameterSpec("ecs_min", "-", "gas ECS band widening delta_min below n0 (1 + kappa p_min)"),
    "ecs_max": ParameterSpec("ecs_max", "-", "gas ECS band widening delta_max above n0 (1 + kappa p_max)"),
    "gravity": ParameterSpec("gravity", "m/s^2", "magnitude of gravity (its direction is kept)"),
    "initial_speed": ParameterSpec("initial_speed", "m/s", "largest initial fluid speed (the scene's initial "
                                   "velocity field is scaled to it)"),
}


def _phase_index(sim: Simulation, gas: bool, name: str) -> int:
    for k, ph in enumerate(sim.setup.phases):
        if ph.gas == gas:
            return k
    raise ConfigError(f"parameter {name!r}: scene {sim.config.scene!r} has no {'gas' if gas else 'liquid'} phase")


def default_chunk(n_steps: int) -> int:
    """Checkpoint chunk length L ≈ √n (memory O(√n)): of the divisors of n, the one with the smallest L + n/L (the
    states kept plus the steps recomputed at once) when that is at most 1.25 times the cost of L = round(√n);
    else round(√n).

    A divisor leaves no shorter last chunk, which would be a second copy of the step (forward and backward) in the
    compiled program: 50 steps run as 5 × 10 rather than 7 × 7 + 1.
    """
    root = max(1, int(round(math.sqrt(n_steps))))
    cost = root + math.ceil(n_steps / root)
    best = min((d for d in range(1, n_steps + 1) if n_steps % d == 0), key=lambda d: (d + n_steps // d, d))
    return best if best + n_steps // best <= 1.25 * cost else root


class Rollout:
    """A pure, differentiable n-step run of a configured simulation.

    Args:
        sim: the simulation (scene, configuration and initial state); its neighbour capacities are reused.
        n_steps: number of time steps.
        params: names (``PARAMETERS``) of the parameters the rollout is a function of.
        checkpoint: chunk length L for √n checkpointing, ``None`` for the default √n, 0 for none.
        probes: extra pressure probes (added after the scene's own, in the output's probe axis).
        regions: extra region probes.
        save_solves: with checkpointing, keep each step's PPE solution (N floats per step of the chunk being
            recomputed) so the backward pass recomputes the step's operators but not its CG solve.
    """

    def __init__(self, sim: Simulation, n_steps: int, params: tuple[str, ...] | list[str], checkpoint: int | None = None,
                 probes: tuple[Probe, ...] = (), regions: tuple[RegionProbe, ...] = (), save_solves: bool = True):
        if n_steps < 1:
            raise ConfigError(f"a rollout needs at least one step, got n_steps = {n_steps}")
        for p in params:
            if p not in PARAMETERS:
                raise ConfigError(f"unknown parameter {p!r}; differentiable parameters: {', '.join(PARAMETERS)}")
        self.sim = sim
        self.n_steps = int(n_steps)
        self.params = tuple(params)
        self.checkpoint = default_chunk(n_steps) if checkpoint is None else int(checkpoint)
        self.save_solves = bool(save_solves)
        m = sim.model
        self.model = dataclasses.replace(m, probes=m.probes + tuple(probes), regions=m.regions + tuple(regions))
        self.probe_names = [p.name for p in self.model.probes]
        self.region_names = [r.name for r in self.model.regions]
        fluid = np.asarray(sim.state.kind) == FLUID
        speed = np.hypot(*np.asarray(sim.state.vel)[:, fluid]) if fluid.any() else np.zeros(1)
        self._speed_ref = float(speed.max()) if speed.size else 0.0
        if "initial_speed" in self.params and self._speed_ref == 0.0:
            raise ConfigError(f"parameter 'initial_speed': scene {sim.config.scene!r} starts at rest")
        if "gamma_gas" in self.params and not sim.model.adiabatic:
            raise ConfigError("parameter 'gamma_gas': the scene's gas follows the linear EOS; set params.gamma_gas > 0"
                              " (e.g. 1.4) for the adiabatic one")
        self._index = {}
        for p in self.params:
            if p.endswith("_liquid"):
                self._index[p] = _phase_index(sim, False, p)
            elif p.endswith("_gas"):
                self._index[p] = _phase_index(sim, True, p)
        self._forward = None
        self._vg: dict[Any, Callable] = {}

    # ------------------------------------------------------------------------------------------------------------
    def base_values(self) -> dict[str, float]:
        """The configured value of every rollout parameter."""
        ph, out = self.sim.physics, {}
        for p in self.params:
            k = self._index.get(p)
            if p.startswith("cs_"):
                out[p] = float(ph.cs[k])
            elif p == "gamma_gas":
                out[p] = float(ph.gamma[k])
            elif p.startswith("nu_"):
                out[p] = float(ph.nu[k])
            elif p.startswith("rho_"):
                out[p] = float(ph.rho[k])
            elif p == "ecs_min":
                out[p] = float(ph.ecs_bounds[0])
            elif p == "ecs_max":
                out[p] = float(ph.ecs_bounds[1])
            elif p == "gravity":
                out[p] = float(jnp.linalg.norm(ph.gravity))
            elif p == "initial_speed":
                out[p] = self._speed_ref
        return out

    def initial(self, values: dict[str, Any]) -> tuple[State, Physics]:
        """The initial state and physics with ``values`` written in (traced)."""
        ph, state = self.sim.physics, self.sim.state
        cs, nu, rho, bounds, g, gamma = ph.cs, ph.nu, ph.rho, ph.ecs_bounds, ph.gravity, ph.gamma
        for p, v in values.items():
            if p not in self.params:
                raise ConfigError(f"value given for {p!r}, which is not a parameter of this rollout {self.params}")
            v = jnp.asarray(v, dtype=jnp.float64)
            k = self._index.get(p)
            if p.startswith("cs_"):
                cs = cs.at[k].set(v)
            elif p == "gamma_gas":
                gamma = gamma.at[k].set(v)
            elif p.startswith("nu_"):
                nu = nu.at[k].set(v)
            elif p.startswith("rho_"):
                rho = rho.at[k].set(v)
            elif p == "ecs_min":
                bounds = bounds.at[0].set(v)
            elif p == "ecs_max":
                bounds = bounds.at[1].set(v)
            elif p == "gravity":
                g0 = self.sim.physics.gravity
                g = g0 * (v / jnp.linalg.norm(g0))
            elif p == "initial_speed":
                state = state._replace(vel=state.vel * (v / self._speed_ref))
        return state, ph._replace(cs=cs, nu=nu, rho=rho, ecs_bounds=bounds, gravity=g, gamma=gamma)

    # ------------------------------------------------------------------------------------------------------------
    def __call__(self, values: dict[str, Any]) -> Outputs:
        """Run the rollout (pure: jit-, grad- and vmap-able)."""
        state, phys = self.initial(values)
        model = self.model

        def one(phys_, s, _):
            s, rec = advance(s, phys_, model)
            sg = jax.lax.stop_gradient
            diag = {"converged": sg(rec.converged), "finite": sg(rec.finite), "max_speed": sg(rec.max_speed),
                    "cell_overflow": sg(rec.cell_overflow), "list_overflow": sg(rec.list_overflow),
                    "max_cell_count": sg(rec.max_cell_count), "max_neighbors": sg(rec.max_neighbors),
                    "cg_iters": sg(rec.cg_iters), "residual": sg(rec.residual)}
            return s, (rec.time, rec.probes, rec.regions, rec.front, rec.body_force, diag)

        def chunk(s, phys_, length):
            return jax.lax.scan(lambda c, x: one(phys_, c, x), s, None, length=length)

        L = self.checkpoint
        if L <= 0 or L >= self.n_steps:
            final, ys = chunk(state, phys, self.n_steps)
        else:
            n_chunks, rest = divmod(self.n_steps, L)
            policy = jax.checkpoint_policies.save_only_these_names(ppe.SOLUTION_NAME) if self.save_solves else None
            ck = jax.checkpoint(chunk, static_argnums=(2,), policy=policy)
            final, ys = jax.lax.scan(lambda c, _: ck(c, phys, L), state, None, length=n_chunks)
            ys = jax.tree.map(lambda a: a.reshape((n_chunks * L,) + a.shape[2:]), ys)
            if rest:
                final, ys2 = ck(final, phys, rest)
                ys = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), ys, ys2)
        t, probes, regions, front, body_force, diag = ys
        return Outputs(time=t, probes=probes, regions=regions, front=front, final=final, diagnostics=diag,
                       body_force=body_force)

    # ------------------------------------------------------------------------------------------------------------
    def _fitted(self, run: Callable[[], Any], diagnostics: Callable[[Any], dict]) -> Any:
        """``run()`` (which uses ``self.model``), redone with grown neighbour capacities until no list overflows
        (``jcmps.driver.fit_capacity``; a growth drops the compiled functions); ``diagnostics(out)`` picks the
        rollout's diagnostics out of its result."""

        def attempt(model):
            out = run()
            return out, NeighbourUsage.of(jax.device_get(diagnostics(out)))

        def grew(model):
            self.model, self._forward, self._vg = model, None, {}

        return fit_capacity(attempt, self.model, grew)[0]

    def _check(self, diag) -> None:
        d = jax.device_get(diag)
        bad = ~np.asarray(d["finite"])
        if bad.any():
            raise GradientError(f"the rollout blew up at step {int(np.argmax(bad)) + 1} (non-finite pressure or "
                                "positions)")
        if self.model.solver.stop_on_failure and not np.all(d["converged"]):
            k = int(np.argmax(~np.asarray(d["converged"])))
            raise GradientError(f"the PPE did not converge at step {k + 1} of the rollout (relative residual "
                                f"{float(d['residual'][k]):.3g}, tolerance {self.model.solver.tol:g})")

    def forward(self, values: dict[str, Any]) -> Outputs:
        """Compiled forward run (capacities grown and rerun on overflow; a blow-up raises GradientError)."""

        def run():
            if self._forward is None:
                self._forward = jax.jit(self.__call__)
            return self._forward({k: jnp.asarray(v, jnp.float64) for k, v in values.items()})

        out = self._fitted(run, lambda o: o.diagnostics)
        self._check(out.diagnostics)
        return out

    def value_and_grad(self, loss: Callable[..., jax.Array], values: dict[str, Any], key: Any = None,
                       has_aux: bool = False, extra: dict[str, Any] | None = None):
        """(loss, {name: d loss / d name}) at ``values``, compiled once per ``key`` (the identity of ``loss`` if
        None). With ``has_aux``, ``loss`` returns (scalar, aux) and the result is ((scalar, aux), grads). With
        ``extra`` (a dict of scalars the loss, not the rollout, depends on, e.g. a time shift), ``loss`` is called
        as ``loss(outputs, extra)`` and the gradients include the extra names.

        Raises GradientError naming the parameter if a derivative is not finite.
        """
        key = (id(loss) if key is None else key, extra is not None)

        def run():  # rerun after a growth with the same rollout values (the extras stay apart)
            if key not in self._vg:
                def f(v, e):
                    out = self(v)
                    r = loss(out) if e is None else loss(out, e)
                    val, aux = r if has_aux else (r, None)
                    return val, (aux, out.diagnostics)

                self._vg[key] = jax.jit(jax.value_and_grad(f, argnums=(0, 1), has_aux=True))
            vals = {k: jnp.asarray(v, jnp.float64) for k, v in values.items()}
            ext = None if extra is None else {k: jnp.asarray(v, jnp.float64) for k, v in extra.items()}
            return self._vg[key](vals, ext)

        (val, (aux, diag)), (grads, gext) = self._fitted(run, lambda o: o[0][1][1])
        if gext:
            grads = {**grads, **gext}
            values = {**values, **extra}
        self._check(diag)
        grads = {k: float(g) for k, g in grads.items()}
        bad = [k for k, g in grads.items() if not math.isfinite(g)]
        if bad:
            raise GradientError(
                "non-finite gradient of the loss with respect to " + ", ".join(
                    f"{k} (d loss/d {k} = {grads[k]}, at {k} = {float(values[k]):.6g})" for k in bad))
        if not math.isfinite(float(val)):
            raise GradientError(f"non-finite loss {float(val)} at {dict((k, float(v)) for k, v in values.items())}")
        return ((float(val), aux) if has_aux else float(val)), grads


# ----------------------------------------------------------------------------------------------------------------
# Finite-difference check
# ----------------------------------------------------------------------------------------------------------------


def fd_check(rollout: Rollout, loss: Callable[[Outputs], jax.Array], values: dict[str, float], param: str,
             rel_step: float = 1e-4, abs_step: float | None = None) -> dict[str, float]:
    """Compare d loss/d ``param`` from autodiff with central finite differences.

    The central difference (L(θ + h) − L(θ − h)) / 2h is taken at h and at h/4: for a smooth function both agree
    with the derivative to O(h²); a piecewise-constant decision (surface flag, band membership, neighbour) flipping
    inside ±h would make them disagree by O(jump/h), which ``fd_consistency`` shows.

    Returns dict with ``grad``, ``fd``, ``fd_quarter``, ``rel_error`` (|grad − fd|/|fd|), ``fd_consistency``
    (|fd − fd_quarter|/|fd|), ``h``, ``loss``.
    """
    val, grads = rollout.value_and_grad(loss, values)
    x = float(values[param])
    h = abs_step if abs_step is not None else rel_step * max(abs(x), 1e-12)

    def at(xv):
        v = dict(values)
        v[param] = xv
        return float(loss(rollout.forward(v)))

    fd = (at(x + h) - at(x - h)) / (2 * h)
    fd4 = (at(x + h / 4) - at(x - h / 4)) / (h / 2)
    g = grads[param]
    scale = abs(fd) if fd != 0 else 1.0
    return {"param": param, "value": x, "loss": val, "grad": g, "fd": fd, "fd_quarter": fd4, "h": h,
            "rel_error": abs(g - fd) / scale, "fd_consistency": abs(fd - fd4) / scale}


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """(result, seconds) of ``fn()`` with every array blocked on."""
    t0 = time.perf_counter()
    r = jax.block_until_ready(fn())
    return r, time.perf_counter() - t0


__all__ = ["GradientError", "Outputs", "PARAMETERS", "Rollout", "default_chunk", "fd_check", "timed"]
