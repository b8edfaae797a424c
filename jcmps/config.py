"""Configuration: static scheme switches, solver options, phases and run options.

Two kinds of settings exist and they are kept apart on purpose:

* **Static** settings (``Scheme``, ``SolverOptions``, ``RunOptions``) choose which code is compiled. They are
  frozen, hashable dataclasses passed to ``jax.jit`` as static arguments, so a scheme that is switched off costs
  nothing at run time (its code is never traced).
* **Physical float parameters** (``Phase`` densities, viscosities, sound speeds, gravity, Δt, ECS bounds) become a
  pytree of arrays (``jcmps.particles.Physics``) that is traced, differentiable and vmappable.

Every dataclass here can be read from a TOML table; unknown keys, wrong types and non-physical values raise
``ConfigError`` naming the field and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Literal


class ConfigError(ValueError):
    """A user error in a scene, a configuration file or a ``--set`` override."""


# Keys that are no longer fields. ``from_table`` looks a refused key up here (only a key that is not a current field
# of its table), so a scene file or a ``--set`` written for an older version gets an error that says what became of
# it. Keys are "<table>.<name>" as a user writes them; a rename maps to the new "<table>.<name>", a removal to a
# one-line reason (what to use instead, where the reasoning is, the last commit that had it).
RENAMED_KEYS: dict[str, str] = {
    "scheme.adaptive_dt": "run.adaptive_dt",
    "scheme.adaptive_dt_min": "run.adaptive_dt_min",
    "scheme.step_retries": "run.step_retries",
    "scheme.retry_displacement": "run.retry_displacement",
}
_REMOVED_UNUSED = "removed (no scene used it; see docs/findings.md, last in commit 7dac1e4)"
REMOVED_KEYS: dict[str, str] = {
    "scheme.projection": _REMOVED_UNUSED,
    "scheme.projection_wall_kappa": _REMOVED_UNUSED,
    "scheme.projection_dummies": _REMOVED_UNUSED,
    "scheme.hl_normalisation": _REMOVED_UNUSED,
    "scheme.density_relaxation": _REMOVED_UNUSED,
    "scheme.xsph": _REMOVED_UNUSED,
    "scheme.surface_gas_count": _REMOVED_UNUSED,
    "scheme.wall_source": _REMOVED_UNUSED,
    "scheme.gradient_offset": _REMOVED_UNUSED,
}


# ----------------------------------------------------------------------------------------------------------------
# Static scheme switches
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scheme:
    """Which MPS operators are compiled (all static).

    Attributes:
        source: ``"hs"`` for the higher-order source (1/n0)(Dn/Dt)* (Khayyer & Gotoh 2009), ``"standard"`` for
            the classic γ (n* − n0)/(n0 Δt²).
        relaxation: γ of the standard source (ignored by HS).
        laplacian: ``"hl"`` for the higher-order Laplacian (5 − d) re / r³ (Khayyer & Gotoh 2010), ``"standard"``
            for 2d/(λ n0) w.
        hs_normalisation: ``"lattice"`` scales the HS source so that −(s/n0) Dn/Dt equals ∇·u exactly for linear
            velocity fields on the initial lattice (s = 0.808 at re = 3.1 l0), which a compressible phase needs
            (the liquid–gas scenes set it); ``"published"`` (s = 1, the default) fits the incompressible dam break
            better (RMS ΔZ 0.026 vs 0.046 against Koshizuka & Oka). ECS, the gas band and phase areas use s too.
        ecs: error-compensating source (Khayyer & Gotoh 2011).
        gas_density_relaxation: with ``multiphase``, γ_g of the same term on gas rows only,
            γ_g s (n − n_ref)/(n0 Δt) with n_ref the gas ECS band edge (n itself inside the band, ``gas_ecs``,
            ``gas_ecs_band``): a gas particle whose n has drifted from its EOS n0 (1 + κ_g p / s) is pulled back
            whatever its (Dn/Dt)^k; liquid rows are unchanged; 0 (the default) is off.
        gradient: ``"symmetric"`` (p_i + p_j: antisymmetric pair forces, momentum conserving), ``"standard"``
            (p_j − p̂_i), ``"difference"`` (p_j − p_i) or ``"cmps"`` ((p_i + p_j) − (p̂_i + p̂_j), which vanishes for
            linear fields; see ``jcmps.operators.gradient``).
        gc: gradient correction matrix C_i (Khayyer & Gotoh 2011).
        gc_det_min: GC falls back to the uncorrected gradient where det of the moment matrix, relative to its
            lattice value 1/d², is below this.
        dynamic_stabilisation: after the projection, pairs that the new velocities would bring closer than
            ``ds_distance`` l0 are set back to that distance along their direction (Tsuruta, Khayyer & Gotoh 2013;
            ``jcmps.scheme.stabilise.dynamic_stabilisation``).
        ds_distance: the dynamic stabilisation's pair distance, in l0; with ``multiphase`` a gas particle's share
            of it is scaled by its EOS spacing 1/(1 + ε(p)) (``jcmps.scheme.stabilise.gas_spacing``).
        collision: pairwise collision impulse for r < collision_distance · l0.
        restitution: coefficient of restitution of the collision model.
        clip_negative_pressure: set negative pressures to zero after the solve (single-phase liquid practice).
        re_n: radius of the number density, free-surface test and gradient, in units of l0.
        re_ppe: radius of the HS source, Laplacians and PPE, in units of l0.
        surface_beta: free surface where n_i < β n0 ...
        surface_asymmetry: ... and the neighbourhood is lopsided, |(1/n0) Σ_j w_ij r_ij / r| above this (a flat
            free surface gives 0.28 at re = 2.1 l0, an interior particle a few hundredths); or, whatever the
            asymmetry, where n_i < surface_beta_low · n0 (isolated particles); for a gas particle that rule uses
            surface_beta_gas instead (an expanded gas is not void, but a gas particle flung off the gas is).
        surface_count: a liquid or wall particle is also on the free surface, whatever its n_i, when it has fewer
            than ``surface_count`` · N0 neighbours within re_n (N0 = the lattice count, 12 at re = 2.1 l0). The
            default 0.65 (7.8 at 2.1 l0) takes the particles with fewer neighbours than one on a flat free surface
            (8 = 0.67 N0; the row below it has 11): fragments, jet tips, convex corners (5). n_i alone misses a
            spray fragment: one neighbour at r = 0.3 l0 gives w = re/r − 1 = 6 ≈ 0.9 n0, so colliding drops of a
            few particles read n ≥ 0.97 n0, become interior rows coupled only to distant free-surface rows (or to
            none: p = S Δt/κ), and take a pressure that sends them apart several times faster than they met.
            Gas particles, and with ``multiphase`` liquid and wall particles with a gas neighbour, are exempt: they
            border gas, not void. 0 turns the rule off.
        surface_pressure: the Dirichlet value of the free-surface rows: ``"zero"``, or ``"extrapolated"`` (the
            default), the pressure half a spacing inside the surface, max(0, −(l0/2) n̂·∇p^k) on liquid rows
            (``jcmps.scheme.surface.surface_pressure``).
        surface_blend: ramps in n and in the asymmetry instead of the thresholds β, a_max and β_low on the fluid
            rows with no solid neighbour: such a row enters the free surface gradually, as a PPE unknown pulled
            towards its surface value by a penalty φ/(1 − φ) times its Laplacian diagonal
            (``jcmps.scheme.surface``); rows below (β_low − 0.05) n0 and the count rule's rows stay Dirichlet rows,
            and rows with a wall or dummy neighbour keep the thresholds (their flag's change is the contact). On
            by default; off: the threshold rules everywhere.
        multiphase: compile the variable-density and gas terms (see the multiphase PPE).
        fds: with ``multiphase``, smooth the density at phase interfaces (FDS, ``jcmps.multiphase``); off, every
            particle keeps its phase's ρ0 in the Laplacian weight and the pressure acceleration.
        gas_ecs: with ``multiphase`` and ``ecs``, compensate gas particles only outside their EOS band (the
            paper's modified ECS); off, gas particles are pulled back to n0 like the liquid (the standard ECS).
        gas_ecs_band: with ``gas_ecs``, whose pressures set a gas particle's band edges p̂_min, p̂_max
            (``jcmps.multiphase.ecs_band_reference``): ``"member"`` (the default: the particle and every fluid or
            wall neighbour within re_n, so a gas particle next to a liquid at p_l has n_max = n0 (1 + κ_g p_l / s)
            and is never compensated below it), ``"gas"`` (the particle and its gas neighbours: the band is the
            gas's own EOS at the gas pressures around it) or ``"self"`` (the particle's own pressure only: with
            zero widening the band is the point n0 (1 + κ_g p_i / s) of its EOS).
        shifting: α of a Fickian particle shift (Lind et al. 2012 style, ``jcmps.multiphase.shift``) applied to the
            positions after the step, δr_i = −α l0² ⟨∇C⟩_i with C = n/n0 over all particles within re_n, limited to
            ``shifting_max`` l0 per step; 0 (the default) is off. Free-surface particles are not shifted.
        shifting_phases: which fluid particles are shifted: ``"gas"`` (gas phases only) or ``"fluid"`` (all).
        shifting_max: largest shift per step, in l0.
        liquid_shifting: α of the optimised shift of the liquid particles (``jcmps.scheme.stabilise.optimised_shift``:
            full in the bulk, tangential near the free surface, none on splashes); 0 is off.
        closed_compatibility: in a PPE without any Dirichlet row (a closed tank), remove the net source of the
            unknown rows in proportion to κ (``jcmps.ppe.closed_domain_compatibility``): the gas pressure level of
            a rigid closed box no longer integrates the discrete divergence error.
        mixture_kappa: with ``multiphase``, fluid particles with neighbours of another phase take the Shepard
            average of κ = 1/(ρ0 Cs²) over their neighbourhood (Wood's mixture compressibility,
            ``jcmps.multiphase.mixture_compressibility``) in the PPE diagonal and source; walls stay rigid.
        mixture_kappa_rows: which rows take the mixture κ: ``"fluid"`` (the default: liquid and gas rows with a
            neighbour of another phase) or ``"liquid"`` (liquid rows only: gas rows keep κ_g, so a gas pocket
            follows its own EOS p = ρ_g Cs² ε even where it is a few particles thin).
        surface_gas_volume: with ``multiphase``, the free-surface test counts each gas neighbour with its volume
            relative to the lattice, n0/n_j (at most 1/surface_beta_gas), so that a particle facing an expanded gas
            is not taken for a free surface (p = 0 inside a pressurised gas film); see
            ``jcmps.multiphase.volume_weighted_surface_terms``. Off (the default): plain counts.
        interface_source: with ``multiphase`` and the HS source, which neighbours a liquid row's source counts
            (``jcmps.multiphase.phase_source_terms``): ``"all"`` (the default: every active neighbour, so a liquid
            row next to a gas reads the gas's approach or compression as its own); ``"phase"``: a liquid row's
            (Dn/Dt) runs over its non-gas neighbours only (liquid, wall, dummy) and its n (for ECS) counts each gas
            neighbour by its volume, w_ij n0/n_j; gas and wall rows keep every neighbour. Both are zero at a flat
            interface at rest on the lattice.
        wall_kappa: with ``multiphase`` and the MPS projection, a wall row takes the compressibility of the liquid
            in its kernel, κ_w,i = (1/n0) Σ_{j liquid, r < re} w_ij κ_j (half of κ_l at a flat wetted wall, 0 at a dry
            one; gas neighbours do not count) instead of κ = 0 (default off). A rigid (κ = 0) wall row meets a
            compressible liquid front as an incompressible contact and answers with a one-step spike that grows as
            Δt shrinks: the liquid impact in void read 1.21 / 1.99 ρ_l c_l V at Δt = 2e-5 / 1e-5 s, and with this
            option 1.11 / 1.23 ρ_l c_l V as a smooth pulse.
        gas_speed_limit: with ``multiphase``, a Mach-number cap M on gas particles: after the projection a gas
            particle faster than M·Cs_gas is slowed to that speed along its own direction (0, the default: off).
            The gas's equation of state in the PPE is the linear acoustic one, valid for M ≪ 1; gas escaping from
            a closing film through a narrowing gap is choked at M = 1 at the throat. Without the cap the escaping
            gas of the liquid impact accelerates from under 150 m/s to 490–1010 m/s in one step at the film's
            closure (the run stops); the momentum the cap removes is that of the gas (ρ_g/ρ_l = 1.2e-3).
        drop_gas_in_walls: with ``multiphase``, a gas particle nearer than l0 to a dummy particle (it has crossed a
            wall's particle layer, into a body or behind a tank wall) is deactivated and counted with the particles
            that left the domain (default off). Measured: in the plate drop at 4 m/s a gas particle trapped between
            the plate's dummy layers bounced at ±270 m/s, step after step, until the pile-up guard stopped the run.
    """

    source: Literal["hs", "standard"] = "hs"
    relaxation: float = 0.2
    laplacian: Literal["hl", "standard"] = "hl"
    hs_normalisation: Literal["lattice", "published"] = "published"
    ecs: bool = True
    gas_density_relaxation: float = 0.0
    gradient: Literal["standard", "symmetric", "difference", "cmps"] = "standard"
    gc: bool = True
    gc_det_min: float = 0.3
    dynamic_stabilisation: bool = False
    ds_distance: float = 0.9
    collision: bool = True
    collision_distance: float = 0.5
    restitution: float = 0.2
    clip_negative_pressure: bool = True
    re_n: float = 2.1
    re_ppe: float = 3.1
    surface_beta: float = 0.97
    surface_asymmetry: float = 0.1
    surface_beta_low: float = 0.8
    surface_beta_gas: float = 0.5
    surface_count: float = 0.65
    surface_pressure: Literal["zero", "extrapolated"] = "extrapolated"
    surface_blend: bool = True
    multiphase: bool = False
    fds: bool = True
    gas_ecs: bool = True
    gas_ecs_band: Literal["member", "gas", "self"] = "member"
    shifting: float = 0.0
    shifting_phases: Literal["gas", "fluid"] = "gas"
    shifting_max: float = 0.1
    liquid_shifting: float = 0.0
    closed_compatibility: bool = False
    surface_gas_volume: bool = False
    mixture_kappa: bool = False
    mixture_kappa_rows: Literal["fluid", "liquid"] = "fluid"
    interface_source: Literal["all", "phase"] = "all"
    wall_kappa: bool = False
    gas_speed_limit: float = 0.0
    drop_gas_in_walls: bool = False

    def validate(self) -> None:
        _check_choice("scheme.source", self.source, ("hs", "standard"))
        _check_choice("scheme.laplacian", self.laplacian, ("hl", "standard"))
        _check_choice("scheme.hs_normalisation", self.hs_normalisation, ("lattice", "published"))
        _check_choice("scheme.gradient", self.gradient, ("standard", "symmetric", "difference", "cmps"))
        _check_choice("scheme.mixture_kappa_rows", self.mixture_kappa_rows, ("fluid", "liquid"))
        _check_choice("scheme.gas_ecs_band", self.gas_ecs_band, ("member", "gas", "self"))
        _check_choice("scheme.interface_source", self.interface_source, ("all", "phase"))
        _check_range("scheme.gas_speed_limit", self.gas_speed_limit, 0.0, 1e3)
        _check_choice("scheme.shifting_phases", self.shifting_phases, ("gas", "fluid"))
        _check_range("scheme.shifting", self.shifting, 0.0, 1.0)
        _check_range("scheme.shifting_max", self.shifting_max, 0.0, 1.0)
        _check_range("scheme.relaxation", self.relaxation, 0.0, 1.0, low_open=True)
        _check_range("scheme.gas_density_relaxation", self.gas_density_relaxation, 0.0, 1.0)
        _check_range("scheme.re_n", self.re_n, 1.0, 6.0, low_open=True)
        _check_range("scheme.re_ppe", self.re_ppe, 1.0, 6.0, low_open=True)
        _check_range("scheme.surface_beta", self.surface_beta, 0.0, 1.0)
        _check_range("scheme.surface_asymmetry", self.surface_asymmetry, 0.0, 1.0)
        _check_range("scheme.surface_beta_gas", self.surface_beta_gas, 0.0, 1.0)
        _check_range("scheme.surface_beta_low", self.surface_beta_low, 0.0, 1.0)
        _check_range("scheme.surface_count", self.surface_count, 0.0, 1.0)
        _check_range("scheme.gc_det_min", self.gc_det_min, 0.0, 1.0)
        _check_range("scheme.collision_distance", self.collision_distance, 0.0, 1.0)
        _check_range("scheme.restitution", self.restitution, 0.0, 1.0)

    @classmethod
    def standard_mps(cls, **overrides: Any) -> Scheme:
        """Classic MPS (Koshizuka & Oka): standard source, Laplacian and gradient, no ECS or GC."""
        base = dict(source="standard", laplacian="standard", ecs=False, gradient="standard", gc=False)
        base.update(overrides)
        return cls(**base)


@dataclass(frozen=True)
class SolverOptions:
    """Pressure Poisson solve (static).

    Attributes:
        method: ``"cg"`` (the system is symmetric positive definite) or ``"gmres"``.
        tol: relative residual target ‖b − A x‖_∞ ≤ tol ‖b‖_∞ of the diagonally scaled system.
        max_iters: iteration cap per solve.
        warm_start: start from the previous step's pressure.
        stop_on_failure: stop the run when a solve does not reach ``tol`` (otherwise it is reported).
        max_n_ratio: the run stops (a blow-up) when a fluid particle's number density exceeds this many n_ref
            (particles piled onto each other; measured peaks in dam breaks: 1.42 n0, 1.72 n0 with classic MPS).
            n_ref is n0, or for a gas particle its EOS number density at its pressure, n0 (1 + ε(p)/s), and for a
            particle beside a gas n0 (1 + ε̄/s) with ε̄ the kernel mean of its neighbours' strain
            (``jcmps.step.reference_density_ratio``): a gas squeezed by its pressure is not piled up.
        min_n_ratio: ... or when a fluid particle off the free surface, with neighbours, falls below this many
            n_ref (a gas expanded far past what its pressure allows).
        preconditioner: CG preconditioner (``jcmps.ppe.preconditioner``): ``"none"``; ``"jacobi"`` (the identity:
            the scaled operator has a unit diagonal); ``"chebyshev"`` (a polynomial in the operator);
            ``"multigrid"`` (one V-cycle of an aggregation multigrid on the neighbour cell grid); ``"auto"``
            (default): multigrid for a state of at least ``multigrid_min_particles`` particles, none below (on 2
            CPU cores the V-cycle costs more than the iterations it saves up to about 12 000 particles: 0.68× the
            step without it at 2 956, 0.91× at 6 792, 1.0× at 12 697; docs/benchmarks.md, "Small steps").
        chebyshev_degree, chebyshev_ratio: degree of the Chebyshev preconditioner and the ratio λ_max/λ_min of the
            interval it inverts on.
        smoother_degree, smoother_ratio: the multigrid's Chebyshev smoother (applied before and after the coarse
            correction) and the ratio λ_max/λ_low of the upper part of the spectrum it damps.
        multigrid_coarsest: coarsen until at most this many aggregates remain (then solved densely). Kept small:
            the dense Cholesky of a 128–240 aggregate level took anywhere from 0.25 to 100 ms per call on the
            shared 2-core CPU (the LAPACK call is erratic there), against 0.01 ms at 16.
        density_tol: with ε > 0 (default 1e-6), the solve also stops once the residual, as a one-step
            number-density error Δt² √D_i |r̂_i| (``jcmps.ppe.tolerance``), is below ε at every particle, even
            above ``tol``; 0: off (``tol`` alone). In the Koshizuka & Oka dam break the scheme's own density
            deviation (largest mean n/n0, 1.02774 at ε = 0) is the same within 1e-5 at ε = 1e-6 and 1e-5 and moves to
            1.02694 at 1e-4, while CG needs 73, 39, 26 and 11 iterations per step; the validation cases stay
            within their run-to-run scatter at 1e-6 and 1e-5. The one-particle load at a wedge's wetting front
            does not: the wedge scene keeps ε = 0 (see ``jcmps.scenes.slamming``). Finite-difference checks of
            gradients need ``density_tol = 0`` with a tight ``tol``: a stop on an absolute threshold makes the
            iteration count, hence the solution, jump with the parameters.
        multigrid_float32: apply the V-cycle in single precision (half the memory traffic; CG, its residual and
            the solution stay in double precision; the solution is then a less smooth function of the parameters
            within the tolerance, which finite-difference checks at tight tolerances notice).
    """

    method: Literal["cg", "gmres"] = "cg"
    tol: float = 1e-8
    max_iters: int = 2000
    warm_start: bool = True
    stop_on_failure: bool = True
    max_n_ratio: float = 2.5
    min_n_ratio: float = 0.2
    preconditioner: Literal["auto", "none", "jacobi", "chebyshev", "multigrid"] = "auto"
    multigrid_min_particles: int = 10000
    chebyshev_degree: int = 4
    chebyshev_ratio: float = 30.0
    smoother_degree: int = 1
    smoother_ratio: float = 2.0
    multigrid_coarsest: int = 16
    multigrid_float32: bool = False
    density_tol: float = 1e-6

    def validate(self) -> None:
        _check_choice("solver.method", self.method, ("cg", "gmres"))
        _check_choice("solver.preconditioner", self.preconditioner,
                      ("auto", "none", "jacobi", "chebyshev", "multigrid"))
        _check_range("solver.multigrid_min_particles", self.multigrid_min_particles, 0, 10**9)
        _check_range("solver.chebyshev_degree", self.chebyshev_degree, 1, 64)
        _check_range("solver.chebyshev_ratio", self.chebyshev_ratio, 1.0, 1e8, low_open=True)
        _check_range("solver.smoother_degree", self.smoother_degree, 1, 16)
        _check_range("solver.smoother_ratio", self.smoother_ratio, 1.0, 1e4, low_open=True)
        _check_range("solver.multigrid_coarsest", self.multigrid_coarsest, 1, 4096)
        _check_range("solver.density_tol", self.density_tol, 0.0, 0.1)
        _check_range("solver.tol", self.tol, 0.0, 1.0, low_open=True)
        _check_range("solver.max_iters", self.max_iters, 1, 10**7)
        _check_range("solver.max_n_ratio", self.max_n_ratio, 1.0, 1e6, low_open=True)
        _check_range("solver.min_n_ratio", self.min_n_ratio, 0.0, 1.0)


@dataclass(frozen=True)
class RunOptions:
    """Time stepping and output (static).

    Attributes:
        t_end: simulated time [s].
        dt: fixed time step [s]; 0 means "from the Courant number".
        courant: Δt = courant · l0 / u_ref when dt is 0.
        max_courant: a Δt with u_ref Δt / l0 above this is refused before the run starts.
        chunk_steps: steps per compiled ``lax.scan`` chunk (output happens between chunks).
        output_interval: simulated time between particle snapshots [s]; 0 writes only the first and last.
        progress: show a progress bar.
        adaptive_dt: velocity Courant number C of a per-step time step Δt_k = min(Δt, C l0 / max_i |u_i^k|) over
            fluid particles (Δt = ``run.dt`` or the scene's time step, the upper bound), floored at
            ``adaptive_dt_min`` Δt; 0 (the default) keeps the fixed Δt. ``Simulation.run`` then steps until t_end
            is reached (the step count is not known in advance); fixed-count drivers (``jcmps.batch``,
            ``jcmps.differentiable``) still run their step count.
        adaptive_dt_min: the floor of the adaptive step, as a fraction of Δt (a run whose step is held at the floor
            is then stopped by the l0-per-step check, as with a fixed step).
        step_retries: with ``adaptive_dt``, a step whose fastest fluid particle would move more than
            ``retry_displacement`` l0, or whose result is not finite, is taken again from the same state with half
            the step, at most this many times (Δt_k / 2^m; ``jcmps.integrate.step_with_retries``); the adaptive step
            reads the velocity at the step's start, so it cannot see a kick that arises inside the step. 0 (the
            default) is off. It is a compiled ``lax.while_loop``, which is not reverse-differentiable:
            ``jcmps.differentiable`` rollouts step without retries.
        retry_displacement: the displacement, in l0, above which a step is retried (``step_retries``).

    The last four are the integrator's options: ``time_stepping`` hands them to the compiled step (the static
    ``Model``); the others stay on the host, so changing t_end, the output interval or the progress bar
    recompiles nothing.
    """

    t_end: float = 1.0
    dt: float = 0.0
    courant: float = 0.1
    max_courant: float = 0.5
    chunk_steps: int = 100
    output_interval: float = 0.05
    progress: bool = True
    adaptive_dt: float = 0.0
    adaptive_dt_min: float = 0.01
    step_retries: int = 0
    retry_displacement: float = 0.5

    @property
    def time_stepping(self) -> TimeStepping:
        """The integrator's options (Δt control and retries) as the static part of the compiled step sees them."""
        return TimeStepping(self.adaptive_dt, self.adaptive_dt_min, self.step_retries, self.retry_displacement)

    def validate(self) -> None:
        _check_range("run.t_end", self.t_end, 0.0, 1e6, low_open=True)
        _check_range("run.dt", self.dt, 0.0, 10.0)
        _check_range("run.courant", self.courant, 0.0, 10.0, low_open=True)
        _check_range("run.max_courant", self.max_courant, 0.0, 10.0, low_open=True)
        _check_range("run.chunk_steps", self.chunk_steps, 1, 10**6)
        _check_range("run.output_interval", self.output_interval, 0.0, 1e6)
        _check_range("run.adaptive_dt", self.adaptive_dt, 0.0, 1.0)
        _check_range("run.adaptive_dt_min", self.adaptive_dt_min, 0.0, 1.0, low_open=True)
        if isinstance(self.step_retries, bool) or not isinstance(self.step_retries, int) or \
                not 0 <= self.step_retries <= 10:
            raise ConfigError(f"run.step_retries must be an integer in [0, 10], got {self.step_retries!r}")
        if self.step_retries > 0 and self.adaptive_dt <= 0:
            raise ConfigError("run.step_retries needs run.adaptive_dt > 0 (a retried step changes Δt)")
        _check_range("run.retry_displacement", self.retry_displacement, 0.0, 1.0, low_open=True)


@dataclass(frozen=True)
class TimeStepping:
    """The time integrator's static options (``RunOptions.time_stepping``; a field of ``jcmps.model.Model``):
    the adaptive step's Courant number ``adaptive_dt`` (0: the fixed Δt) and floor ``adaptive_dt_min``, and the
    retries of a rejected step (``step_retries``, ``retry_displacement``). See ``RunOptions`` for each."""

    adaptive_dt: float = 0.0
    adaptive_dt_min: float = 0.01
    step_retries: int = 0
    retry_displacement: float = 0.5


@dataclass(frozen=True)
class Phase:
    """A fluid phase: reference density ρ0 [kg/m³], kinematic viscosity ν [m²/s], sound speed Cs [m/s].

    ``cs = inf`` makes the phase incompressible (κ = 1/(ρ Cs²) = 0). ``gas`` phases get the gas ECS (a band of
    admissible number densities instead of n0) and are not taken for free surface when they merely expand.
    ``gamma`` > 0 makes the phase adiabatic, p + p_atm = p_atm (ρ/ρ0)^γ (``jcmps.eos``); its ``cs`` should then be
    the sound speed at rest, √(γ p_atm/ρ0) (``adiabatic``); 0 (the default) is the linear EOS p = ρ0 Cs² ε.
    """

    name: str = "water"
    rho: float = 1000.0
    nu: float = 1.0e-6
    cs: float = 1500.0
    gas: bool = False
    gamma: float = 0.0

    def validate(self, where: str = "phase", suffix: str = "") -> None:
        """Check the values; errors name ``{where}.rho{suffix}`` etc. (``params.rho_liquid``)."""
        _check_range(f"{where}.rho{suffix}", self.rho, 0.0, 1e5, low_open=True)
        _check_range(f"{where}.nu{suffix}", self.nu, 0.0, 1e3)
        if not (self.cs > 0):
            raise ConfigError(
                f"{where}.cs{suffix} must be a positive sound speed [m/s] (or inf for incompressible), got {self.cs!r}"
            )
        if self.gas and math.isinf(self.cs):
            raise ConfigError(f"{where}.cs{suffix} of a gas must be finite (a gas is compressible), got {self.cs!r}")
        if isinstance(self.gamma, bool) or not isinstance(self.gamma, (int, float)) or not (0.0 <= self.gamma <= 10.0):
            raise ConfigError(f"{where}.gamma{suffix} must be 0 (linear EOS) or an adiabatic exponent in (0, 10],"
                              f" got {self.gamma!r}")

    @staticmethod
    def adiabatic_sound_speed(rho: float, gamma: float, p_atm: float) -> float:
        """c = √(γ p_atm/ρ0): the sound speed at rest of an adiabatic phase."""
        return math.sqrt(gamma * p_atm / rho)


WATER = Phase("water", 1000.0, 1.0e-6, 1500.0)
AIR = Phase("air", 1.2, 1.5e-5, 340.0, gas=True)


# ----------------------------------------------------------------------------------------------------------------
# Reading dataclasses from TOML tables
# ----------------------------------------------------------------------------------------------------------------


def _check_choice(name: str, value: Any, choices: tuple) -> None:
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")


def _check_range(name: str, value: float, low: float, high: float, low_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if value < low or value > high or (low_open and value == low):
        bracket = "(" if low_open else "["
        raise ConfigError(f"{name} must be in {bracket}{low:g}, {high:g}], got {value!r}")


def coerce(name: str, value: Any, annotation: Any) -> Any:
    """Convert a TOML (or ``--set``) value to the type a dataclass field declares, or raise ConfigError."""
    origin = typing.get_origin(annotation)
    if origin is Literal:
        if value not in typing.get_args(annotation):
            choices = ", ".join(map(repr, typing.get_args(annotation)))
            raise ConfigError(f"{name} must be one of {choices}, got {value!r}")
        return value
    if annotation is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        raise ConfigError(f"{name} must be true or false, got {value!r}")
    if annotation is int:
        if isinstance(value, bool):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if annotation is float:
        if isinstance(value, bool):
            raise ConfigError(f"{name} must be a number, got {value!r}")
        if isinstance(value, (int, float)):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if annotation is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{name} must be a string, got {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} must be a list, got {value!r}")
        (item,) = set(typing.get_args(annotation)) - {Ellipsis}
        return tuple(coerce(f"{name}[{k}]", v, item) for k, v in enumerate(value))
    raise ConfigError(f"{name}: unsupported type {annotation!r}")


def _check_finite(name: str, value: Any, cls: type, key: str) -> None:
    """No NaN anywhere; ±inf only in a field whose metadata says ``infinite_ok`` (an incompressible sound speed)."""
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            fld = {f.name: f for f in dataclasses.fields(cls)}[key]
            if math.isnan(v) or not (v > 0 and fld.metadata.get("infinite_ok", False)):
                raise ConfigError(f"{name} must be a finite number, got {value!r}")


def _unknown_key(key: str, names: set[str]) -> str:
    """The error for a key that is not a field: renamed, removed, or unknown (with the known keys)."""
    if key in RENAMED_KEYS:
        new = RENAMED_KEYS[key]
        return (f"{key} was renamed {new}; write {new} instead (in a scene file: {new.split('.', 1)[1]} under "
                f"[{new.split('.', 1)[0]}])")
    if key in REMOVED_KEYS:
        reason = REMOVED_KEYS[key]
        return f"{key} was {reason}" if reason.startswith("removed") else f"{key} was removed: {reason}"
    return f"unknown key {key}; known keys: {', '.join(sorted(names))}"


def from_table(cls: type, table: dict[str, Any], where: str, base: Any = None) -> Any:
    """Build dataclass ``cls`` from a TOML table, starting from ``base`` (or the defaults)."""
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in table.items():
        if key not in names:
            raise ConfigError(_unknown_key(f"{where}.{key}", names))
        values[key] = coerce(f"{where}.{key}", value, hints[key])
        _check_finite(f"{where}.{key}", values[key], cls, key)
    obj = dataclasses.replace(base, **values) if base is not None else cls(**values)
    return obj


def as_table(obj: Any) -> dict[str, Any]:
    """A dataclass as a plain dict (for TOML output)."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


__all__ = [
    "AIR",
    "WATER",
    "ConfigError",
    "Phase",
    "RunOptions",
    "Scheme",
    "SolverOptions",
    "TimeStepping",
    "as_table",
    "coerce",
    "from_table",
]
