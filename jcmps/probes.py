"""Probes evaluated every step: pressure sensors and the surge front.

A pressure sensor at point c with radius R reports the weighted mean of the pressure of fluid and wall particles
within R, weights (1 − |r − c|/R); it reports 0 where no such particle is within R (no water, no load).
The surge front is the largest x of any active fluid particle (the leading edge of a dam-break surge).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp


@dataclass(frozen=True)
class Probe:
    """A pressure sensor: ``name``, centre (``x``, ``y``) [m], averaging ``radius`` [m]."""

    name: str
    x: float
    y: float
    radius: float


def probe_pressures(probes: tuple[Probe, ...], pos, p, has_pressure):
    """(n_probes,) weighted mean pressure around each probe."""
    if not probes:
        return jnp.zeros((0,))
    out = []
    for pr in probes:
        r = jnp.hypot(pos[0] - pr.x, pos[1] - pr.y)
        w = jnp.where(has_pressure & (r < pr.radius), 1.0 - r / pr.radius, 0.0)
        total = jnp.sum(w)
        out.append(jnp.where(total > 0, jnp.sum(w * p) / jnp.where(total > 0, total, 1.0), 0.0))
    return jnp.stack(out)


def surge_front(pos, fluid):
    """Largest x of the active fluid particles."""
    return jnp.max(jnp.where(fluid, pos[0], -jnp.inf))
