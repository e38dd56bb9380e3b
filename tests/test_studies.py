"""Short reruns of every study, and the Python examples of the README and docs/guide/python.md (examples cannot go
stale)."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from toolbox.studies import STUDIES, baselines

from .readme_tables import doc_table, readme_table

ROOT = Path(__file__).resolve().parent.parent


def test_baselines_study_short(tmp_path):
    cfg = baselines.Config(cases=("fig5b", "fig5e"), duration=8.0)
    res = baselines.main(tmp_path, cfg)
    rows = {(r["case"], r["method"]): r for r in res["rows"]}
    assert rows[("fig5b", "fixed")]["rms_e"] < rows[("fig5b", "none")]["rms_e"]
    for name in ("table.csv", "table.md", "startup.json", "manifest.json"):
        assert (tmp_path / name).is_file()
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["config"]["duration"] == 8.0 and {e["name"] for e in man["scenarios"]} == {"fig5b", "fig5e"}
    s = res["startup"]
    # was rel 1e-3 and 1e-4; measured 1.36e-7 and 4.4e-7 (3x margins)
    assert s["slow_pole"]["tau"] == pytest.approx(s["measured_envelope_fit_0_5s"]["tau"], rel=4e-7)
    assert s["u_ff_steady_amplitude"] == pytest.approx(s["u_ff_steady_amplitude_theory"], rel=1.5e-6)


def test_every_study_has_run_main_and_summary():
    for name, mod in STUDIES.items():
        assert callable(mod.run) and callable(mod.main) and mod.SUMMARY, name


@pytest.mark.parametrize("page", ["README.md", "docs/guide/python.md"])
def test_readme_python_example_runs(page):
    text = (ROOT / page).read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, f"{page} has no Python example"
    for code in blocks:
        exec(compile(code, page, "exec"), {})


def test_estimators_study_short(tmp_path):
    from toolbox.studies import estimators

    cfg = estimators.Config(cases=("fig4a", "fig4b", "fig4c", "fig4d"), loops=("fixed",), noise_sigmas=(1e-5,),
                            duration=4.0, cost_samples=200, cost_repeat=1)
    res = estimators.main(tmp_path, cfg)
    for name in ("table.csv", "table.md", "noise.csv", "costs.json", "fig4.png", "manifest.json"):
        assert (tmp_path / name).is_file()
    rows = {(r["case"], r["estimator"]): r for r in res["rows"]}
    assert rows[("fig4b", "closed_form")]["rms_theta_error"] < 4e-5  # was 1e-3; measured 1.26e-5
    assert set(res["costs"]["estimators"]) == {v[0] for v in estimators.VARIANTS}
    assert res["drift"]["u"]["rms_theta_error_per_quarter"][-1] > res["drift"]["u"]["rms_theta_error_per_quarter"][0]


def test_paper_study_short(tmp_path):
    from toolbox.studies import paper as paper_study

    cfg = paper_study.Config(cases=("fig4b", "fig5b", "fig5d"), estimators=("seek", "closed_form"), duration=4.0,
                             ablation=False)
    res = paper_study.main(tmp_path, cfg)
    for name in ("fig4.png", "fig5.png", "table.csv", "table.md", "manifest.json"):
        assert (tmp_path / name).is_file()
    import csv as _csv

    with open(tmp_path / "table.csv") as fh:
        header = next(_csv.reader(fh))
    assert header == list(paper_study.TABLE_COLUMNS)
    rows = res["rows"]
    methods = {(r["case"], r["method"], r["estimator"]) for r in rows}
    for m in ("none", "fixed", "fixed+dob", "oracle", "oracle+dob"):
        assert ("fig5b", m, "") in methods
    for est in ("seek", "closed_form"):
        assert ("fig5b", "vpm+dob", est) in methods
    fixed = next(r for r in rows if r["case"] == "fig5b" and r["method"] == "fixed")
    assert fixed["rms_theta_error"] == "" and fixed["estimator"] == ""
    assert "Fair comparison" in (tmp_path / "table.md").read_text()


def _readme_fair_rows():
    return doc_table("docs/paper.md", "paper-table")[1]


#: The fair-comparison table (docs/paper.md) prints 4 significant digits (toolbox.run.output.markdown_table,
#: ".4g"): half a unit of the 4th digit is at most 5e-4 of the value
README_TABLE_RTOL = 5e-4


def _table_value(get, case, label):
    """A fair-comparison column recomputed from the study's rows: 'METHOD' or 'METHOD (ESTIMATOR)' is that run's
    rms_e (a bare method that estimates is the table's seek run), 'A / B' their ratio, and 'better with the DOB'
    who has the lower rms_e of vpm+dob (seek) and fixed+dob."""

    def rms(name):
        m = re.fullmatch(r"(.+?)(?: \((\w+)\))?", name.strip())
        method, est = m.group(1), m.group(2) or ""
        key = (case, method, est) if (case, method, est) in get else (case, method, "seek")
        return float(get[key]["rms_e"])

    if label == "better with the DOB":
        return "vpm" if rms("vpm+dob (seek)") < rms("fixed+dob") else "fixed"
    if " / " in label:
        num, den = label.split(" / ")
        return rms(num) / rms(den)
    return rms(label)


def test_readme_numbers_come_from_the_code():
    """Every row and every column of the fair-comparison table (docs/paper.md), recomputed with the paper study's own
    code (toolbox.studies.paper.run over the table's cases, the seek, the paper's 40 s, then fair_comparison):
    each number to the 4 printed digits, against both the study's fair_comparison and the same columns derived
    here from its rows (rms_e per run, the ratios, the winner).  The columns are read from the page's header:
    a stale page (new numbers, a new or missing column or case) fails; regenerate it with
    ``python -m toolbox study paper`` and ``studies/update_readme.py``.  The README's results summary shows the
    same columns for the Fig. 5 cases: each of its cells is checked against the study's too."""
    from toolbox import paper
    from toolbox.studies import paper as paper_study

    rows = _readme_fair_rows()
    cases = tuple(rows)
    assert set(cases) == set(paper.SCENARIOS), "docs/paper.md: cases missing: run the paper study and update_readme.py"
    header = list(next(iter(rows.values())))
    # the table's runs only: its cases, the seek, the paper's 40 s; every other part of the study off (the
    # ablation, and the verdict grid where the study has one)
    wanted = {"cases": cases, "estimators": ("seek",), "duration": None, "ablation": False, "verdict": "off"}
    known = {f.name for f in dataclasses.fields(paper_study.Config)}
    res = paper_study.run(paper_study.Config(**{k: v for k, v in wanted.items() if k in known}))
    fair = {r["case"]: r for r in paper_study.fair_comparison(res["rows"], cases)}
    get = {(r["case"], r["method"], r["estimator"]): r for r in res["rows"]}
    assert set(header) == set(next(iter(fair.values()))), "docs/paper.md: columns differ from fair_comparison's"
    stale = []
    for case in cases:
        for col in header[1:]:
            shown, study, derived = rows[case][col], fair[case][col], _table_value(get, case, col)
            if isinstance(study, str):
                ok = shown == study == derived
            else:
                ok = (float(shown) == pytest.approx(study, rel=README_TABLE_RTOL)
                      and float(shown) == pytest.approx(derived, rel=README_TABLE_RTOL))
            if not ok:
                stale.append(f"{case} / {col}: page {shown}, study {study}, derived {derived}")
    assert not stale, "docs/paper.md fair-comparison table is stale:\n" + "\n".join(stale)
    summary = readme_table("results-summary")[1]
    assert set(summary) <= set(cases) and {"fig5a", "fig5b", "fig5c", "fig5d", "fig5e"} <= set(summary)
    for case, row in summary.items():
        for col in (c for c in row if c in fair[case] and c != "case"):
            study = fair[case][col]
            ok = row[col] == study if isinstance(study, str) else float(row[col]) == pytest.approx(
                study, rel=README_TABLE_RTOL)
            if not ok:
                stale.append(f"{case} / {col}: README summary {row[col]}, study {study}")
    assert not stale, "README results summary is stale:\n" + "\n".join(stale)


def test_dob_claim_study_short(tmp_path):
    from toolbox.studies import dob_claim

    res = dob_claim.main(tmp_path, dob_claim.Config(ratios=(0.8, 1.0, 1.4), n_freq=120))
    for name in ("gap.csv", "stability.csv", "table.md", "dob_claim.png", "startup.json", "manifest.json"):
        assert (tmp_path / name).is_file()
    gaps = {r["case"]: r for r in res["gaps"]}
    assert gaps["theta/theta_m = 1"]["max_gap"] < 1e-9
    assert gaps["theta/theta_m = 1.4"]["max_gap_below_10_rad_s"] < 1e-2 < gaps["theta/theta_m = 1.4"]["max_gap"]
    assert all(r["margin_with_dob"] > 0 for r in res["stability"])


def test_unstable_zero_study_short(tmp_path):
    from toolbox.studies import unstable_zero

    cfg = unstable_zero.Config(cases=("sine (41)",), duration=4.0)
    res = unstable_zero.main(tmp_path, cfg)
    zeros = sorted(z.real for z in res["zeros"])
    assert zeros[0] < -1.0 < zeros[1] < 0  # one sampling zero outside the unit circle
    assert "outside the unit circle" in res["exact_inverse"]
    rows = {(r["method"], r["inverse"]): r for r in res["rows"]}
    for inv in ("zpetc", "zmetc", "npz_ignore"):
        assert rows[("fixed+dob", inv)]["rms_e"] < rows[("fixed", inv)]["rms_e"] < rows[("none", "")]["rms_e"]


def test_ilc_study_short(tmp_path):
    from toolbox.studies import ilc

    res = ilc.main(tmp_path, ilc.Config(cases=("fig5b",), trials=3, duration=4.0))
    for name in ("repetitive.csv", "nonrepetitive.csv", "table.md", "trials.png", "manifest.json"):
        assert (tmp_path / name).is_file()
    rep = res["repetitive"]["fig5b"]
    assert rep["fixed+ilc:inverse"][-1] < rep["fixed+ilc:inverse"][0]
    non = res["nonrepetitive"]["reference frequency"]
    assert non["fixed+ilc:inverse"][-1] > 10 * rep["fixed+ilc:inverse"][-1]  # learning the wrong task


def test_long_run_study_short(tmp_path):
    from toolbox.studies import long_run

    res = long_run.main(tmp_path, long_run.Config(duration=80.0, window=5000))
    inv = res["invariants"]
    assert inv["non_finite"] == 0 and inv["theta_outside_bounds"] == 0
    d = res["phi_drift"]
    assert not d["u"]["bounded"]  # phi = P[u] misses P[d]: grows without bound
    assert d["u_minus_ud"]["bounded"]


def test_multi_vpm_study_short(tmp_path):
    from toolbox.studies import multi_vpm

    cfg = multi_vpm.Config(cases=("lead zero moves",), methods=("fixed", "vpm", "mvpm", "mvpm+dob"), duration=8.0)
    res = multi_vpm.main(tmp_path, cfg)
    for name in ("table.csv", "table.md", "errors.png", "parameters.png", "manifest.json"):
        assert (tmp_path / name).is_file()
    rows = {r["method"]: r for r in res["rows"]}
    assert rows["mvpm"]["rms_e_after_switch"] < rows["fixed"]["rms_e_after_switch"]
    assert rows["vpm"]["at_bound_fraction"] > rows["mvpm"]["at_bound_fraction"]
    assert rows["mvpm"]["max_zero_radius_theta_m"] <= 0.999 + 1e-9


def test_readme_mvpm_row_comes_from_the_code():
    """The multi-parameter table (docs/guide/mvpm.md): recompute the lead-plant row with the study's own code."""
    from toolbox.studies import multi_vpm

    table = doc_table("docs/guide/mvpm.md", "mvpm-table")[1]
    row = next(r for case, r in table.items() if case.startswith("lead zero moves"))
    labels = {"fixed": "fixed", "vpm": "vpm", "vpm, wide bounds": "vpm (wide bounds)", "mvpm": "mvpm",
              "fixed+dob": "fixed+dob", "vpm+dob": "vpm+dob", "mvpm+dob": "mvpm+dob"}
    res = multi_vpm.run(multi_vpm.Config(cases=("lead zero moves",), methods=tuple(labels.values())))
    fresh = {r["method"]: r["rms_e_after_switch"] for r in res["rows"]}
    for col, label in labels.items():
        assert float(row[col]) == pytest.approx(fresh[label], rel=5e-3), col


def test_own_plant_study_short(tmp_path):
    """The own_plant study (issue 32, item 7): the resonant servo's sampling zeros (one outside the unit circle, so
    the exact inverse is refused by name), each case's warnings as the docstring states them, and its files."""
    import control
    import numpy as np

    from toolbox.studies import own_plant

    zeros = np.sort(control.zeros(control.sample_system(own_plant.plant(), own_plant.TS, "zoh")).real)
    assert zeros[0] < -1 < zeros[1] < 0, zeros
    cfg = own_plant.Config(methods=("fixed+dob", "vpm+dob"))
    res = own_plant.main(tmp_path, cfg)
    got = {(r["case"], r["method"]): r for r in res["rows"]}
    codes = {case: set(got[(case, "vpm+dob")]["warnings"].split()) for case in own_plant.CASES}
    assert codes == {"input": {"theta_at_bound", "u_ff_ringing"}, "input, post": {"theta_at_bound"},
                     "input, post, differenced": set(), "output": {"u_ff_ringing"}, "output, post": set(),
                     "output, slow Q": set()}
    assert all(got[(c, "fixed+dob")]["warnings"] == "" for c in own_plant.CASES)
    exact = next(r for r in res["inverses"] if r["inverse"] == "exact")
    assert exact["refused"].startswith("UnstableModelError") and "-9.6" in exact["refused"]
    for f in ("table.csv", "table.md", "inverses.csv", "u_ff.png", "manifest.json"):
        assert (tmp_path / f).is_file(), f
