"""Bifurcation diagram: amplitude of the periodic orbits against speed.

:func:`plot_bifurcation` takes branch data (the continuation branch and/or the
brute-force ramp branch, as CSV paths or dicts of arrays) and ``ax=None`` (a new figure on
the Agg backend when None) and returns the Axes.  Stable orbits are drawn solid,
unstable ones dashed, folds of cycles are marked.  Nothing is shown.
"""
from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_bifurcation", "read_branch_csv"]

_TRUE = ("true", "1", "yes", "y", "t")


def read_branch_csv(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Columns of a branch CSV as arrays (numeric where possible, strings otherwise).

    Parameters
    ----------
    path : CSV file with a header row (e.g. ``continuation_branch.csv`` or ``brute_force_branch.csv``).

    Returns
    -------
    dict name -> array (k,); a ``stable`` column becomes a bool array.
    """
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols: dict[str, np.ndarray] = {}
    if not rows:
        return cols
    for name in rows[0].keys():
        vals = [r.get(name, "") for r in rows]
        if name == "stable":
            cols[name] = np.array([str(v).strip().lower() in _TRUE for v in vals], bool)
            continue
        try:
            cols[name] = np.array([float(v) if v not in ("", None) else np.nan for v in vals], float)
        except ValueError:
            cols[name] = np.array(vals, dtype=object)
    return cols


def _data(src: Any) -> dict[str, np.ndarray] | None:
    if src is None:
        return None
    if isinstance(src, (str, os.PathLike, Path)):
        return read_branch_csv(src) if Path(src).is_file() else None
    if isinstance(src, Mapping):
        return {k: np.asarray(v) for k, v in src.items()}
    raise TypeError(f"branch data must be a CSV path or a mapping of arrays, got {type(src).__name__}")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [i, j] (inclusive) of consecutive equal values of ``mask``."""
    out, i = [], 0
    for j in range(1, mask.size + 1):
        if j == mask.size or mask[j] != mask[i]:
            out.append((i, j - 1))
            i = j
    return out


def _draw_branch(ax, cont: dict[str, np.ndarray], color: str, name: str) -> None:
    """One periodic branch as a line, solid where stable, dashed where unstable.

    Rows with a ``trace`` column (the large branch: its downward and upward traces from one start,
    stored as found) are drawn one trace at a time, so the end of one is not joined to the start of
    the next.
    """
    v = np.asarray(cont["speed_kmh"], float)
    a = np.asarray(cont["amplitude_mm"], float)
    st = np.asarray(cont.get("stable", np.zeros(v.size, bool)), bool)
    traces = np.asarray(cont["trace"], dtype=object) if "trace" in cont else np.zeros(v.size, dtype=object)
    labelled = {True: False, False: False}
    for t0, t1 in _runs(traces):
        for i, j in _runs(st[t0:t1 + 1]):
            i, j = i + t0, j + t0
            # overlap by one point so the line is continuous across stability changes
            jj = min(j + 1, t1)
            s = bool(st[i])
            ax.plot(v[i:jj + 1], a[i:jj + 1], color=color, lw=1.8, ls="-" if s else "--",
                    label=None if labelled[s] else f"{name}, {'stable' if s else 'unstable'}")
            labelled[s] = True


def plot_bifurcation(continuation: Any = None, brute_force: Any = None, ax=None,
                     folds: Sequence[Mapping[str, float]] | None = None,
                     hopf_speed_kmh: float | None = None, title: str | None = None,
                     large_amplitude: Any = None):
    """Draw the bifurcation diagram (amplitude in mm against speed in km/h).

    Parameters
    ----------
    continuation : CSV path or mapping, optional
        Branch with columns ``speed_kmh`` (k,), ``amplitude_mm`` (k,), ``stable`` (k,) bool;
        drawn as one line, solid where stable and dashed where unstable.
    brute_force : CSV path or mapping, optional
        Ramp branch with columns ``speed_kmh``, ``amplitude_mm``, ``direction`` ("up"/"down")
        and optionally ``state``; drawn as markers (up: triangles up, down: triangles down).
    ax : matplotlib Axes, optional
    folds : sequence of mappings with ``speed_kmh`` and ``amplitude_mm``, optional
        Folds of cycles to mark; default: where ``speed_kmh`` of the continuation branch
        turns (interior local extrema).
    hopf_speed_kmh : float, optional
        Marks the Hopf point on the zero line.
    title : str, optional
    large_amplitude : CSV path or mapping, optional
        The large-amplitude (flange-contact) branch, columns as ``continuation``; drawn in
        its own colour (its folds are given in ``folds`` or found where it turns).

    Returns
    -------
    matplotlib Axes
    """
    if ax is None:
        _fig, ax = plt.subplots(figsize=(7.0, 4.5), layout="constrained")
    found: list[dict[str, float]] = []
    for src, color, name in ((continuation, "C0", "continuation"), (large_amplitude, "C4", "large-amplitude branch")):
        cont = _data(src)
        if cont is None or cont.get("speed_kmh") is None or not np.size(cont["speed_kmh"]):
            continue
        _draw_branch(ax, cont, color, name)
        v = np.asarray(cont["speed_kmh"], float)
        a = np.asarray(cont["amplitude_mm"], float)
        if v.size >= 3:
            dv = np.diff(v)
            found += [{"speed_kmh": v[k], "amplitude_mm": a[k]} for k in range(1, v.size - 1) if dv[k - 1] * dv[k] < 0]
    if folds is None:
        folds = found
    if folds:
        fv = [float(f["speed_kmh"]) for f in folds]
        fa = [float(f["amplitude_mm"]) for f in folds]
        ax.plot(fv, fa, "o", ms=7, mfc="none", mec="C3", mew=1.5, label="fold of cycles")
        for x, y in zip(fv, fa):
            ax.annotate(f"{x:.1f} km/h", (x, y), textcoords="offset points", xytext=(6, -12), fontsize=8, color="C3")
    bf = _data(brute_force)
    if bf is not None and bf.get("speed_kmh") is not None and np.size(bf["speed_kmh"]):
        v = np.asarray(bf["speed_kmh"], float)
        a = np.asarray(bf["amplitude_mm"], float)
        d = np.asarray(bf.get("direction", np.array(["up"] * v.size)), dtype=object)
        st = np.asarray(bf.get("state", np.array(["periodic"] * v.size)), dtype=object)
        for direction, marker, color in (("up", "^", "C2"), ("down", "v", "C1")):
            m = np.array([str(x) == direction for x in d])
            if m.any():
                # filled: the run settled on a cycle; hollow: at rest, growing or undecided
                periodic = np.array([str(x) == "periodic" for x in st])
                ax.plot(v[m & periodic], a[m & periodic], marker, ms=4, color=color, ls="none",
                        label=f"brute force, ramp {direction}")
                if (m & ~periodic).any():
                    ax.plot(v[m & ~periodic], a[m & ~periodic], marker, ms=4, color=color, mfc="none", ls="none",
                            label=f"brute force, ramp {direction} (not periodic)")
        for key, name, style in (("hopf_speed_kmh", "ramp v_b", "--"), ("nonlinear_critical_speed_kmh", "ramp v_n", ":")):
            val = bf.get(key)
            if val is not None and np.ndim(val) == 0 and val.dtype.kind in "fi" and np.isfinite(float(val)):
                ax.axvline(float(val), color="0.3", ls=style, lw=0.8, label=f"{name} = {float(val):g} km/h")
    if hopf_speed_kmh is not None and np.isfinite(hopf_speed_kmh):
        ax.plot([hopf_speed_kmh], [0.0], "s", color="k", ms=6, label=f"Hopf {hopf_speed_kmh:.1f} km/h")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("speed (km/h)")
    ax.set_ylabel("amplitude max |y_w1| (mm)")
    if title:
        ax.set_title(title)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")
    ax.grid(True, lw=0.3)
    return ax
