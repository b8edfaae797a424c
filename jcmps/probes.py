"""Probes evaluated every step: pressure sensors and the surge front.

A pressure sensor at point c with radius R reports the weighted mean of the pressure of fluid and wall particles
within R, weights (1 − |r − c|/R); it reports 0 where no such particle is within R (no water, no load).
A face tap (``tap=True``, on a body) is a transducer of diameter 2R on the body's surface: it reports the force on
its face over its length, Σ_i p_i |n_i ΔS_i| / Σ_i |n_i ΔS_i| over the body's wall particles within R of c (a dry
particle carries p = 0). Its footprint is a physical size, independent of l0, so it converges to the continuum
average over the tap as l0 → 0, while a one-particle load of fixed pressure contributes ∝ l0 / 2R and vanishes.
The surge front is the largest x of any active liquid particle (the leading edge of a dam-break surge).
A region probe (a gas pocket, say) reports the mean pressure of the particles of one phase inside a box, their
area A = Σ A_i, A_i = l0² / (1 + s(n_i/n0 − 1)) (the trapped volume per unit span in 2D), their number N (so that
N l0² / A − 1 is the pocket's mean volumetric strain, and ρ0 Cs² times it the pressure its equation of state gives)
and their volume-weighted mean pressure p̄_V = Σ p_i A_i / A. For the linear EOS p_i = ρ0 Cs² (l0²/A_i − 1),
p̄_V = ρ0 Cs² (N l0²/A − 1) exactly, however unevenly the pocket is strained; the particle mean Σ p_i / N is not
(it exceeds the EOS of the summed area by the strain's spread).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp


@dataclass(frozen=True)
class Probe:
    """A pressure sensor: ``name``, centre (``x``, ``y``) [m], averaging ``radius`` [m]; with ``body`` ≥ 0 it is
    mounted on that rigid body and moves with it ((x, y) is its position at the start); ``tap``: a face tap on
    that body (the module docstring)."""

    name: str
    x: float
    y: float
    radius: float
    body: int = -1
    tap: bool = False


def probe_pressures(probes: tuple[Probe, ...], pos, p, has_pressure, body_pos=None, body=None, wall_length=None):
    """(n_probes,) weighted mean pressure around each probe (``body_pos``: (n_bodies, 2) body displacements;
    for taps, ``body``: (N,) body index of each particle, ``wall_length``: (N,) |n ΔS| of wall particles, else 0)."""
    if not probes:
        return jnp.zeros((0,))
    out = []
    for pr in probes:
        cx, cy = pr.x, pr.y
        if pr.body >= 0:
            cx, cy = cx + body_pos[pr.body, 0], cy + body_pos[pr.body, 1]
        r = jnp.hypot(pos[0] - cx, pos[1] - cy)
        if pr.tap:
            w = jnp.where((body == pr.body) & (r <= pr.radius), wall_length, 0.0)
        else:
            w = jnp.where(has_pressure & (r < pr.radius), 1.0 - r / pr.radius, 0.0)
        total = jnp.sum(w)
        out.append(jnp.where(total > 0, jnp.sum(w * p) / jnp.where(total > 0, total, 1.0), 0.0))
    return jnp.stack(out)


def surge_front(pos, liquid):
    """Largest x of the active liquid particles."""
    return jnp.max(jnp.where(liquid, pos[0], -jnp.inf))


@dataclass(frozen=True)
class RegionProbe:
    """Mean pressure, area, count and volume-weighted mean pressure of phase ``phase`` inside the box
    [x0, x1] × [y0, y1]."""

    name: str
    x0: float
    y0: float
    x1: float
    y1: float
    phase: int


def region_values(regions: tuple[RegionProbe, ...], pos, p, area, phase, fluid):
    """(n_regions, 4): mean pressure [Pa], area [m²], particle count and volume-weighted mean pressure
    Σ p_i A_i / Σ A_i [Pa] of each region's phase inside its box."""
    if not regions:
        return jnp.zeros((0, 4))
    out = []
    for rg in regions:
        m = fluid & (phase == rg.phase) & (pos[0] >= rg.x0) & (pos[0] <= rg.x1) & (pos[1] >= rg.y0) & (pos[1] <= rg.y1)
        count = jnp.sum(m)
        mean_p = jnp.sum(jnp.where(m, p, 0.0)) / jnp.maximum(count, 1)
        total = jnp.sum(jnp.where(m, area, 0.0))
        volume_p = jnp.sum(jnp.where(m, p * area, 0.0)) / jnp.where(total > 0, total, 1.0)
        out.append(jnp.stack([mean_p, total, count.astype(mean_p.dtype), volume_p]))
    return jnp.stack(out)
