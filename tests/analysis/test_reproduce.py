"""`railhunt reproduce`: report beside the paper's values, the paper's c_sx, persisted sections and parts,
the same numbers from one worker (in process) and from two (a local dask cluster)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from railhunt.analysis.cli import main
from railhunt.analysis.paper.reproduce import reproduce
from railhunt.model.params import load_params, with_param


SMALL = ("contact", "linear", "tables23")   # tables23 has two parts (one per table)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """The small section set on two workers (a local dask cluster)."""
    out = tmp_path_factory.mktemp("reproduce")
    lines: list[str] = []
    result = reproduce(out, quick=True, log=lines.append, sections=SMALL, workers=2)
    return out, result, lines


def _without_timings(value):
    """``value`` with every wall-clock field (``elapsed_s``) dropped: they differ from run to run."""
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if k != "elapsed_s"}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def _results(out):
    return {name: _without_timings(json.loads((out / "sections" / f"{name}.json").read_text())["result"])
            for name in SMALL}


def test_one_worker_gives_the_numbers_of_two(quick_run, tmp_path):
    out, result, _ = quick_run
    assert result["workers"] == 2
    serial = reproduce(tmp_path, quick=True, sections=SMALL, workers=1)
    assert serial["workers"] == 1
    assert all(s["status"] == "ok" for s in serial["sections"].values()), serial["sections"]
    assert _results(tmp_path) == _results(out)   # every number, exactly
    assert serial["headline"] == result["headline"]
    assert set(result["sections"]["tables23"]["parts"]) == {"table2", "table3"}


def test_a_lost_part_is_recomputed_alone(quick_run, tmp_path):
    import shutil

    out, _, _ = quick_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "sections" / "tables23" / "table3.json").unlink()
    lines: list[str] = []
    again = reproduce(copy, quick=True, log=lines.append, sections=("tables23",), workers=1)
    assert any(line.startswith("tables23 (table2): reused") for line in lines), lines
    assert any(line.startswith("tables23 (table3): ok") for line in lines), lines
    assert again["sections"]["tables23"]["status"] == "ok"
    assert _results(copy)["tables23"] == _results(out)["tables23"]


def test_report_puts_railhunt_beside_the_paper(quick_run):
    out, result, _ = quick_run
    assert result["sections"]["linear"]["status"] == "ok"
    md = (out / "report.md").read_text()
    assert "541.50" in md and "631.00" in md  # the paper's linear critical speeds stand beside ours
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html  # figures embedded: the HTML file stands alone
    assert (out / "figures" / "fig4_real_part.png").exists() and (out / "figures" / "fig5_root_locus.png").exists()


def test_linear_section_uses_the_papers_nominal_yaw_damping(quick_run):
    """The paper's tables use c_sx = 2.453e5: the report's speed is that case, not the data file's 2.89e5."""
    from railhunt.analysis.studies.linear import critical_speed

    _, result, _ = quick_run
    expected = critical_speed(with_param(load_params(), "c_sx", 2.453e5), "none")["linear_critical_speed_kmh"]
    assert result["headline"]["linear_critical_speed_kmh"]["none"] == pytest.approx(expected, abs=0.01)
    other = critical_speed(load_params(), "none")["linear_critical_speed_kmh"]
    assert abs(other - expected) > 1.0


def test_finished_sections_are_reused(quick_run):
    out, first, _ = quick_run
    lines: list[str] = []
    again = reproduce(out, quick=True, log=lines.append, sections=("contact", "linear"), workers=2)
    assert any(line.startswith("linear: reused") for line in lines)
    assert any(line.startswith("contact: reused") for line in lines)
    assert again["headline"]["linear_critical_speed_kmh"] == first["headline"]["linear_critical_speed_kmh"]


def test_cli_json_is_one_object_and_files_stay_under_out(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    assert main(["reproduce", "--out", str(out), "--quick", "--json", "--workers", "1", "--sections", "linear"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["sections"]) == {"linear"} and result["workers"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_relative_out_folder_gives_the_html_report_with_its_figures(tmp_path, capsys, monkeypatch):
    """``--out results`` as the README writes it: the HTML embeds the figures the Markdown links."""
    import base64

    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "--out", "results", "--quick", "--json", "--workers", "1", "--sections", "contact"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["status"] == "ok" and result["html"] == str(Path("results") / "report.html")
    html = (tmp_path / "results" / "report.html").read_text()
    figure = (tmp_path / "results" / "figures" / "contact_delta_r.png").read_bytes()
    assert base64.b64encode(figure).decode("ascii") in html
    assert "](figures/contact_delta_r.png)" in (tmp_path / "results" / "report.md").read_text()


def test_zero_workers_is_exit_2(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--quick", "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_unknown_section_is_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["reproduce", "--out", str(tmp_path), "--quick", "--sections", "figure9"])
    assert info.value.code == 2 and "figure9" in capsys.readouterr().err


@pytest.mark.slow
def test_quick_cli_run_completes_every_section(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--quick", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["sections"]) == {"contact", "linear", "tables23", "conicity", "what_reproduces", "figure8",
                                      "tables45", "simulations"}
    assert all(s["status"] == "ok" for s in result["sections"].values()), result["sections"]


def test_quick_time_histories_at_the_papers_speeds_and_one_own_speed(tmp_path, monkeypatch):
    """The plan without computing the runs: a stand-in part records its speed; without Figure 8 in the run the
    own speed is the fallback Hopf speed + 25 km/h; the report says what the --quick set leaves out."""
    from railhunt.analysis.paper import reproduce as module

    def stand_in(ctx, tag, v):
        return {tag: {"none": {"state": "decaying", "y0_mm": 0.5}}, "speeds_kmh": {tag: v}}, {}

    monkeypatch.setattr(module, "_simulations", stand_in)
    result = reproduce(tmp_path, quick=True, sections=("simulations",), workers=1)
    sim = result["sections"]["simulations"]
    assert sim["status"] == "ok" and list(sim["parts"]) == ["paper_600", "paper_690", "railhunt_above_hopf"]
    stored = json.loads((tmp_path / "sections" / "simulations.json").read_text())["result"]
    assert stored["speeds_kmh"] == {"paper_600": 600.0, "paper_690": 690.0,
                                    "railhunt_above_hopf": module.FALLBACK_HOPF_KMH + 25.0}
    md = (tmp_path / "report.md").read_text()
    assert "Hopf speed (gyro none, Figure 8) + 25 km/h (the --quick set: the full run also at + 110 km/h, 20 s" in md


def test_tables45_takes_figure8s_large_fold_as_its_seed(monkeypatch, tmp_path):
    """Figure 8's diagram and Tables 4-5 trace the same large branch down to the same fold (their settings differ
    only past the fold): the full run's Tables 4-5 reuse the diagram's seed instead of tracing it again."""
    from railhunt.analysis.paper import reproduce as rep
    from railhunt.analysis.paper import tables

    calls = []
    monkeypatch.setattr(tables, "tables_4_5", lambda *a, **kw: calls.append(kw) or {})
    ctx = rep._Context(tmp_path, rep.ReproduceOptions(), load_params())
    seed = {"fold": {"speed_kmh": 265.2, "x0": [0.0] * 52}, "steps": 1600, "branch_steps": 800, "refinement": None}
    diagram = {"status": "ok", "result": {"large_fold_seed": {"none": seed}}}
    rep._tables45(ctx, "none", inputs={"figure8.none.diagram": diagram})
    rep._tables45(ctx, "none", inputs={"figure8.none.diagram": {**diagram, "status": "failed"}})
    rep._tables45(ctx, "none")
    assert [c["large_seeds"] for c in calls] == [{"none": seed}, None, None]
    # the plan: each gyro's Tables 4-5 part reads its Figure 8 diagram part, which is planned before it
    plan = rep._plan(rep.ReproduceOptions())
    tags = [p.tag for parts in plan.values() for p in parts]
    for part in plan["tables45"]:
        assert part.inputs == (f"figure8.{part.name}.diagram",)
        assert tags.index(part.inputs[0]) < tags.index(part.tag)


def test_a_long_message_in_a_report_table_loses_its_explanations_not_its_numbers():
    from railhunt.analysis.paper.reproduce import _cell_text

    message = ("derailment criterion: wheel w4L has Y/Q = 0.392 above Nadal's limit 0.101 since t = 8.38 s, for "
               "0.055 s >= --derail-time 0.05 s (flange climb; the run stopped and keeps the samples up to this one) "
               "at t = 8.435 s")
    assert _cell_text(message) == ("derailment criterion: wheel w4L has Y/Q = 0.392 above Nadal's limit 0.101 since "
                                   "t = 8.38 s, for 0.055 s >= --derail-time 0.05 s at t = 8.435 s")
    long = " ".join(f"word{i}" for i in range(60))
    cut = _cell_text(long)
    assert len(cut) <= 164 and cut.endswith(" ...") and long.startswith(cut[:-4])


def test_figure8_says_why_its_hopf_speed_is_not_the_linear_sections(tmp_path):
    """The linear section runs on the parameter file's contact, Figure 8 on the flange contact: when the two
    differ the report says so with both speeds, and says nothing when they are the same contact."""
    from railhunt.analysis.paper import reproduce as rep_module
    from railhunt.analysis.paper.report import Report

    sec = {"status": "ok", "message": "", "figures": {},
           "result": {"continuation": {"none": {"hopf_speed_kmh": 294.554}, "both": {"hopf_speed_kmh": 298.83}},
                      "brute_force": {"none": {}, "both": {}}}}

    def text(model):
        linear = {"key": {"params": {"model": model}},
                  "result": {"none": {"linear_critical_speed_kmh": 297.04}, "both": {"linear_critical_speed_kmh": 301.56}}}
        rep = Report("t", tmp_path)
        rep_module._report_figure8(rep, tmp_path, sec, linear)
        return rep.markdown()

    assert ("(contact.model = tables), 297.04 / 301.56 km/h without / with gyro" in text("tables")
            and "loses stability at 294.55 / 298.83 km/h" in text("tables"))
    assert "Why the Hopf speeds" not in text(rep_module.FLANGE_CONTACT)
