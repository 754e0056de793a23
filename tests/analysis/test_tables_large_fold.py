"""Tables 4-5's v_n as the fold of the large-amplitude (flange) branch: curve readings against branch folds (slow).

:func:`railhunt.analysis.paper.tables.large_fold_rows` locates the large branch's fold at the
nominal (k_px 1.37e7 N/m, c_sx 2.453e5 N s/m) by the whole diagram's own steps (a settled
simulation at 600 km/h, shooting, a pseudo-arclength trace down through the fold, the fold found by
the sign change of the tangent's speed component and located again on twice the RK4 mesh when its
Floquet data fail the gate), then continues it as a curve of folds of cycles in (speed, k_px) and
reads that curve by Newton on the minimally augmented shooting system.  Two comparisons:

* at the nominal k_px the curve's Newton reading and the branch's located fold are two algorithms
  for the same fold on the same mesh: they agree within the located fold's precision (and that fold
  is :func:`railhunt.analysis.studies.diagram.study`'s ``large_amplitude_fold_kmh``);
* at k_px = 1.315e7 N/m (the paper's first Table 4 row) the curve's reading agrees with a direct
  :func:`railhunt.analysis.studies.diagram.study` at that k_px (its own simulation, branch and fold)
  within 0.5 km/h.

Gyro none, quasi-elastic contact through the flange on laterally flexible rails (4.5e7 N/m per rail).
"""
from __future__ import annotations

import math

import pytest

from railhunt.analysis.paper import tables
from railhunt.analysis.studies import diagram
from railhunt.analysis.studies.continuation import vehicle_for
from railhunt.model.params import load_params

pytestmark = pytest.mark.slow

K_PX = 1.315e7  # N/m, the first row of the paper's Table 4
K_PX0 = 1.37e7  # N/m, the nominal


@pytest.fixture(scope="module")
def rows():
    return tables.large_fold_rows(gyros=("none",), k_px_values=(K_PX, K_PX0), c_sx_values=())


def test_the_curve_at_the_nominal_is_the_large_branch_fold(rows):
    seed = rows["info"]["none"]["seed"]
    nominal = rows["table4"][1]
    assert nominal["k_px"] == K_PX0 and nominal["large_note"] == "", nominal
    # located by the branch (on LMA/60E1 at c_sx 2.453e5 "suspect" on the 800-step mesh, its trivial multiplier
    # off 1 by more than 1e-3, and "converged" when located again on 1600 steps)
    assert seed["note"] == "" and seed["status"] != "guess", seed
    # the branch's fold is located to its precision (measured 5.6e-3 km/h); the curve's reading is a
    # Newton solve of the fold system on the same mesh (measured 1.9e-4 km/h apart, precision 5.6e-3, on 1600 steps)
    assert math.isfinite(seed["precision_kmh"]), seed
    assert abs(nominal["v_n_large_kmh"] - seed["speed_kmh"]) <= seed["precision_kmh"], (nominal, seed)
    # the same flange-contact cycle (about 8 mm of y_w1; flat in the speed at the fold)
    assert nominal["large_amplitude_mm"] == pytest.approx(seed["amplitude_mm"], rel=0.02)
    assert nominal["large_frequency_hz"] == pytest.approx(seed["frequency_hz"], rel=1e-3)


def _direct(k_px):
    settings = tables.large_table_settings()
    setup = vehicle_for(tables.flange_params(load_params()), "none", settings.small, k_px=k_px,
                        c_sx=tables.TABLE_C_SX_NOMINAL)
    return diagram.study(setup, settings)


def test_the_seed_is_the_diagrams_large_fold(rows):
    # large_branch_fold runs the diagram's own steps (it needs the fold's state, which the diagram does not report)
    direct = _direct(K_PX0)
    assert direct.status == "ok", direct.message
    assert rows["info"]["none"]["seed"]["speed_kmh"] == pytest.approx(direct.large_amplitude_fold_kmh, abs=1e-9)


def test_the_curve_off_nominal_agrees_with_a_direct_diagram(rows):
    row = rows["table4"][0]
    assert row["k_px"] == K_PX and row["large_note"] == "", row
    direct = _direct(K_PX)
    assert direct.status == "ok", direct.message
    # measured: curve 270.165923 km/h, direct 270.165922 km/h (1e-6 apart; the direct fold's precision 3.5e-4)
    assert abs(row["v_n_large_kmh"] - direct.large_amplitude_fold_kmh) < 0.5, (row, direct.large_fold)
    assert row["large_amplitude_mm"] == pytest.approx(direct.large_fold["amplitude_mm"], rel=0.05)
