"""The reproduction report's Tables 4-5: the small-branch fold, the large-branch fold (the paper's v_n) and the paper's.

Stand-in section results (no computation): the full run's rows carry ``v_n_large_kmh`` (a row the
fold-of-cycles curve could not give is NaN with a ``large_note``, which the report prints instead of a
number); the --quick rows do not, and the nominal row's large fold then comes from Figure 8.
"""
from __future__ import annotations

import math

from railhunt.analysis.paper.report import Report
from railhunt.analysis.paper.reproduce import _report_tables45


def _row(k_px, c_sx, **large):
    return {"gyro": "none", "k_px": k_px, "c_sx": c_sx, "v_b_kmh": 309.1, "v_n_kmh": 309.09, "paper_v_b_kmh": 556.0,
            "paper_v_n_kmh": 385.0, "status": "ok", **large}


def _text(rep):
    return rep.markdown()


def test_full_rows_show_the_large_fold_and_the_reason_of_a_missing_one(tmp_path):
    res = {"table4": [_row(1.315e7, 2.453e5, v_n_large_kmh=270.17, large_note=""),
                      _row(1.37e7, 2.453e5, v_n_large_kmh=math.nan, large_note="curve reading not_reached: k_px")],
           "table5": [_row(1.37e7, 2.453e5, v_n_large_kmh=265.2, large_note="")]}
    rep = Report("r", tmp_path)
    _report_tables45(rep, {"status": "ok", "result": res}, figure8=None)
    md = _text(rep)
    assert "v_n, fold of the large branch" in md and "v_n, fold of the small branch" in md
    assert "270.17" in md and "265.20" in md and "none (see note)" in md
    assert "curve reading not_reached: k_px" in md
    assert "corresponds to the column" in md and "read by Newton" in md


def test_quick_rows_take_the_nominal_large_fold_from_figure8(tmp_path):
    res = {"table4": [_row(1.37e7, 2.453e5)], "table5": [_row(1.37e7, 2.453e5)]}
    fig8 = {"result": {"large_amplitude_fold_kmh": {"none": 265.197}}}
    rep = Report("r", tmp_path)
    _report_tables45(rep, {"status": "ok", "result": res}, figure8=fig8)
    md = _text(rep)
    assert md.count("265.20") == 2 and "Only the nominal row's large-branch fold" in md
