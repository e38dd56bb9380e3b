"""Short reruns of every study, and the README's Python example (examples cannot go stale)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from toolbox.studies import STUDIES, baselines

ROOT = Path(__file__).resolve().parent.parent


def test_baselines_study_short(tmp_path):
    cfg = baselines.Config(cases=("fig5b", "fig5e"), duration=8.0)
    res = baselines.main(tmp_path, cfg)
    rows = {(r["case"], r["method"]): r for r in res["rows"]}
    assert rows[("fig5b", "fixed")]["rms_e"] < rows[("fig5b", "none")]["rms_e"]
    for name in ("table.csv", "table.md", "startup.json", "manifest.json"):
        assert (tmp_path / name).is_file()
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["config"]["duration"] == 8.0 and set(man["scenarios"]) == {"fig5b", "fig5e"}
    s = res["startup"]
    assert s["slow_pole"]["tau"] == pytest.approx(s["measured_envelope_fit_0_5s"]["tau"], rel=1e-3)
    assert s["u_ff_steady_amplitude"] == pytest.approx(s["u_ff_steady_amplitude_theory"], rel=1e-4)


def test_every_study_has_run_main_and_summary():
    for name, mod in STUDIES.items():
        assert callable(mod.run) and callable(mod.main) and mod.SUMMARY, name


def test_readme_python_example_runs():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no Python example"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})


def test_estimators_study_short(tmp_path):
    from toolbox.studies import estimators

    cfg = estimators.Config(cases=("fig4a", "fig4b", "fig4c", "fig4d"), loops=("fixed",), noise_sigmas=(1e-5,),
                            duration=4.0, cost_samples=200, cost_repeat=1)
    res = estimators.main(tmp_path, cfg)
    for name in ("table.csv", "table.md", "noise.csv", "costs.json", "fig4.png", "manifest.json"):
        assert (tmp_path / name).is_file()
    rows = {(r["case"], r["estimator"]): r for r in res["rows"]}
    assert rows[("fig4b", "closed_form")]["rms_theta_error"] < 1e-3
    assert set(res["costs"]["estimators"]) == {v[0] for v in estimators.VARIANTS}
    assert res["drift"]["u"]["rms_theta_error_per_quarter"][-1] > res["drift"]["u"]["rms_theta_error_per_quarter"][0]
