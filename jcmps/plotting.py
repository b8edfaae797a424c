"""Plots a user opens: probe pressure histories, particle snapshots, comparisons with reference data."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .particles import DUMMY, FLUID, WALL  # noqa: E402


def probe_history(result, path: str | Path, title: str | None = None) -> Path:
    """All pressure probes of a run against time, in kPa."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name in result.probe_names:
        t, p = result.probe(name)
        ax.plot(t, p / 1e3, lw=0.9, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("p [kPa]")
    ax.set_title(title or f"{result.config.scene}: probe pressures")
    ax.grid(alpha=0.3)
    if result.probe_names:
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def particles(state, path: str | Path, field: str = "p", title: str | None = None) -> Path:
    """Particles coloured by pressure (``field="p"``) or speed (``"speed"``); walls grey, dummies light grey."""
    path = Path(path)
    pos = np.asarray(state.pos)
    kind = np.asarray(state.kind)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for k, colour in ((DUMMY, "0.85"), (WALL, "0.5")):
        m = kind == k
        ax.scatter(pos[0, m], pos[1, m], s=2, c=colour, linewidths=0)
    m = kind == FLUID
    values = np.asarray(state.p) if field == "p" else np.hypot(*np.asarray(state.vel))
    sc = ax.scatter(pos[0, m], pos[1, m], s=3, c=values[m] / (1e3 if field == "p" else 1), cmap="viridis",
                    linewidths=0)
    fig.colorbar(sc, ax=ax, label="p [kPa]" if field == "p" else "|u| [m/s]")
    ax.set_aspect("equal")
    ax.set_title(title or f"t = {float(state.time):.3f} s")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def comparison(curves, path: str | Path, xlabel: str, ylabel: str, title: str, band=None) -> Path:
    """Generic comparison plot: ``curves`` is a list of (x, y, label, style) with style "line" or "points";
    ``band`` an optional (x, low, high, label) shaded uncertainty band."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if band is not None:
        bx, lo, hi, blabel = band
        ax.fill_between(bx, lo, hi, color="k", alpha=0.25, label=blabel, lw=0, zorder=5)
    for k, (x, y, label, style) in enumerate(curves):
        if style == "points":
            ax.plot(x, y, "o", ms=4, mfc="none", label=label, color=f"C{k}")
        else:
            ax.plot(x, y, lw=0.8, label=label, color=f"C{k}", alpha=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
