"""How well the two area measures of a gas pocket see a thin compressed layer of gas.

A strip of gas, ``rows`` rows on a square lattice of spacing d < l0 (area strain l0²/d² − 1), lies between two
liquid lattices of spacing l0. For the strip's interior (away from its ends) it compares with the true area N d²:

* the solver's area, Σ l0² / (1 + s (n_i/n0 − 1)) (``jcmps.multiphase.particle_area``, n_i over all particles
  within re = 3.1 l0, s the HS lattice scale): what the region probe and ``validate.pocket_eos`` read;
* the particles' Voronoi cells (``benchmarks/pocket_rows.py`` reads these), which put the gas–liquid boundary
  half-way between neighbours rather than at d/2 from the gas.

Both over-state a thin compressed strip's area, and the strain N l0²/A − 1 the EOS reads from it is then low;
both converge as the strip thickens. Prints one JSON line per (d, rows). Needs scipy.

Usage::

    python3 benchmarks/pocket_area_bias.py
"""

from __future__ import annotations

import json

import numpy as np
from scipy.spatial import Voronoi, cKDTree

from jcmps.kernels import hs_lattice_scale, lattice_constants

RE = 3.1  # the PPE radius in l0, where the region probe's n is taken


def polygon_area(v) -> float:
    """Shoelace area of a polygon given by its vertices in order."""
    x, y = v[:, 0], v[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))))


def strip_areas(d: float, rows: int, width: float = 60.0, margin: float = 15.0):
    """(true, solver, Voronoi) area of the interior gas particles of the strip (l0 = 1)."""
    gas = [(x, (j + 0.5) * d) for j in range(rows) for x in np.arange(0.0, width, d)]
    top = rows * d
    liquid = [(x + 0.5, top + j + 0.5) for j in range(8) for x in np.arange(0.0, width)]
    liquid += [(x + 0.5, -(j + 0.5)) for j in range(8) for x in np.arange(0.0, width)]
    pts = np.array(gas + liquid)
    tree, vor = cKDTree(pts), Voronoi(pts)
    s, n0 = hs_lattice_scale(RE), lattice_constants(RE, 2).n0
    solver = voronoi = 0.0
    count = 0
    for i in range(len(gas)):
        if not margin < pts[i, 0] < width - margin:
            continue
        r = np.linalg.norm(pts[tree.query_ball_point(pts[i], RE)] - pts[i], axis=1)
        n = float(np.sum(RE / r[r > 0] - 1.0))
        solver += 1.0 / (1.0 + s * (n / n0 - 1.0))
        voronoi += polygon_area(vor.vertices[vor.regions[vor.point_region[i]]])
        count += 1
    return count * d * d, solver, voronoi, count


def main() -> None:
    for d in (0.8, 0.63):
        for rows in (2, 3, 5, 10):
            true, solver, voronoi, count = strip_areas(d, rows)

            def strain(area, count=count):
                return count / area - 1.0  # N l0² / A − 1, l0 = 1

            print(json.dumps({"d_over_l0": d, "rows": rows, "strain_true": round(strain(true), 4),
                              "solver_area_over_true": round(solver / true, 4),
                              "voronoi_area_over_true": round(voronoi / true, 4),
                              "strain_solver": round(strain(solver), 4), "strain_voronoi": round(strain(voronoi), 4)}))


if __name__ == "__main__":
    main()
