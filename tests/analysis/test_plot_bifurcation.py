"""The bifurcation plot draws what the branch data say: one line per trace, dashed where unstable."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from railhunt.analysis.plots.bifurcation import plot_bifurcation  # noqa: E402


def test_the_large_branch_traces_are_not_joined():
    # the large branch as the bifurcation command stores it: the downward trace (stable to the fold, then
    # unstable back up) and the upward trace from the same 600 km/h start; the end of the first (304 km/h,
    # unstable) must not be joined to the start of the second (600 km/h)
    large = {"speed_kmh": np.array([600.0, 400.0, 280.0, 290.0, 304.0, 600.0, 700.0]),
             "amplitude_mm": np.array([9.5, 9.1, 8.0, 7.6, 7.4, 9.5, 9.6]),
             "stable": np.array([True, True, True, False, False, True, True]),
             "trace": np.array(["down"] * 5 + ["up"] * 2, dtype=object)}
    ax = plot_bifurcation(large_amplitude=large)
    segments = [np.asarray(line.get_xdata(), float) for line in ax.get_lines()]
    assert not any(304.0 in x and 600.0 in x and abs(np.where(x == 304.0)[0][0] - np.where(x == 600.0)[0][-1]) == 1
                   for x in segments)
    dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 1 and list(dashed[0].get_xdata()) == [290.0, 304.0]
