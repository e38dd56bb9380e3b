"""Progress on stderr (issue 32, item 3: "study ilc ran 22 s with nothing on stderr"): studies count their runs,
sweeps and trials show theirs, a global --quiet silences all of it (toolbox.core.progress)."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import pytest

import toolbox
from toolbox.core import progress
from toolbox.studies import own_plant

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def at_once(monkeypatch):
    """Progress from the first run on (the threshold is 2 s; these runs are shorter)."""
    monkeypatch.setattr(progress, "SHOW_AFTER_S", 0.0)
    monkeypatch.delenv("VPMFF_QUIET", raising=False)


def test_a_study_counts_its_runs_on_stderr_and_the_trials_inside_stay_quiet(at_once, tmp_path, capsys):
    cfg = own_plant.Config(cases=("input",), methods=("fixed", "fixed+dob+ilc"))
    own_plant.main(tmp_path, cfg)
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith(("study", "ILC"))]
    assert err and all(ln.startswith("study own_plant: ") and " runs in " in ln
                       and ln.endswith("(in this process)") for ln in err), err
    # the last line counts every run: fixed, the 10 ILC trials, 4 inverses (the exact one is refused, not run)
    assert err[-1].startswith("study own_plant: 15 runs in "), err[-1]


def test_quiet_silences_it(at_once, tmp_path, capsys):
    with toolbox.config.use(progress=False):
        own_plant.main(tmp_path, own_plant.Config(cases=("input",), methods=("fixed",)))
    assert "study own_plant" not in capsys.readouterr().err


def test_a_bar_with_a_total_gives_lines_on_a_stream_that_is_not_a_terminal(at_once):
    out = io.StringIO()
    with progress.Progress(20, "work", unit="step", stream=out) as bar:
        for _ in range(20):
            bar.update(1, rms_e=0.5)
    lines = out.getvalue().splitlines()
    assert lines[-1].startswith("work: 20/20 steps, ") and lines[-1].endswith("rms_e 0.5")
    assert 2 <= len(lines) <= 12   # about one line a tenth, not one per step


def test_short_work_stays_silent():
    out = io.StringIO()
    with progress.Progress(None, "quick", stream=out) as bar:
        bar.update(3)
    assert out.getvalue() == ""


def test_cli_quiet_silences_a_sweep(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('base = "fig5b"\nmethods = ["fixed"]\n[axes]\nduration = [1.0, 2.0]\n')
    for flags, shown in (([], True), (["--quiet"], False)):
        p = subprocess.run([sys.executable, "-m", "toolbox", *flags, "sweep", str(spec), "--out",
                            str(tmp_path / f"o{len(flags)}"), "--workers", "1"], cwd=ROOT, capture_output=True,
                           text=True, timeout=300, env={**__import__("os").environ, "VPMFF_QUIET": ""})
        assert p.returncode == 0, p.stderr
        assert ("sweep: 2/2 points" in p.stderr) is shown, p.stderr


def test_a_bad_progress_setting_is_refused_by_name():
    with pytest.raises(TypeError, match=r"config: progress = 'no'; expected True, False or None"):
        with toolbox.config.use(progress="no"):
            pass
