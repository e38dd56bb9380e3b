"""The benchmark suite runs (issue 17, goal 5): at a tiny size, every section writes its figures to suite.json,
and the README's performance table is generated from such a file.  Nothing here checks a timing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SECTIONS = ("main_job", "single_run", "sweep", "batch", "controller_step", "compile_level", "nonlinear", "ilc_bf",
            "identify")


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_suite.py"), "--tiny", "--out", str(out)],
                   check=True, cwd=ROOT, capture_output=True, text=True)
    return json.loads((out / "suite.json").read_text())


def test_suite_runs_at_a_tiny_size_and_writes_every_section(suite):
    assert suite["tiny"] is True
    assert set(SECTIONS) <= set(suite["sections"])
    assert {"cpu", "cores", "python", "casadi", "control", "compiler", "driver_cflags"} <= set(suite["machine"])
    main = suite["sections"]["main_job"]
    assert main["cold_cache_s"] > 0 and main["table_csv_identical_cold_warm"]
    one = suite["sections"]["single_run"]
    # the limit proxy computes the same loop: its e equals simulate()'s (the suite refuses to time it otherwise)
    if "hand_c_ms" in one:
        assert one["hand_c_max_rel_diff_e"] <= 1e-12
    assert one["plain_python_max_abs_diff_e"] == 0.0
    # a marginal run is the difference of two sweeps' times: at the tiny size (40 runs) noise can make it any sign,
    # so only that it was computed is checked here; its value is the benchmark's, at full size (nothing here times)
    assert math.isfinite(suite["sections"]["sweep"]["marginal_ms_1_worker"])
    batch = suite["sections"]["batch"]
    assert math.isfinite(batch["marginal_ms_1_worker"]) and batch["runs_big_seconds_2_workers"] > 0
    assert batch["first_row_s"] is not None and batch["runs_big_peak_rss_mb"] > 0
    assert suite["sections"]["nonlinear"]["nlsys_max_rel_diff_y"] <= 1e-9
    assert suite["sections"]["ilc_bf"]["lifted_matrix_MB_at_10000"] == 800.0
    assert suite["sections"]["identify"]["samples"] == 1024 and suite["sections"]["identify"]["order_given_s"] > 0


def test_readme_performance_table_comes_from_a_full_suite_run(suite, tmp_path):
    """update_readme.py --bench refuses a --tiny suite.json, and the README has the block it writes."""
    sys.path.insert(0, str(ROOT / "studies"))
    import update_readme

    path = tmp_path / "suite.json"
    path.write_text(json.dumps(suite))
    readme = tmp_path / "README.md"
    readme.write_text("<!-- perf-table:start -->\n<!-- perf-table:end -->\n")
    with pytest.raises(SystemExit, match="tiny"):
        update_readme.bench_block(path, readme)
    rows = update_readme.perf_rows(suite)   # the rows themselves build from any suite.json
    assert rows[0]["what"].startswith("main job") and rows[0]["goal"] == "<= 8 s"
    text = (ROOT / "README.md").read_text()
    assert "<!-- perf-table:start -->" in text and "benchmarks/bench_suite.py" in text


def test_the_whole_perf_table_goes_to_its_docs_page_and_the_readme_keeps_the_headlines(suite, tmp_path):
    """update_readme.py --bench ... --perf-page docs/performance.md: every row on the page (issue 31's batch rows
    among them), the README's block the headline rows and a link (a copy of the tiny suite, marked full)."""
    sys.path.insert(0, str(ROOT / "studies"))
    import update_readme

    path = tmp_path / "suite.json"
    path.write_text(json.dumps({**suite, "tiny": False}))
    readme, page = tmp_path / "README.md", tmp_path / "performance.md"
    for f in (readme, page):
        f.write_text("<!-- perf-table:start -->\n<!-- perf-table:end -->\n")
    update_readme.bench_block(path, readme, page)
    rows = update_readme.perf_rows(suite)
    assert any(r["what"].startswith("sweep, marginal run of a one-worker") for r in rows)
    assert all(r["what"] in page.read_text() for r in rows)
    short = readme.read_text()
    assert "performance.md" in short and sum(r["what"] in short for r in rows) < len(rows)
    assert "<!-- perf-table:start -->" in (ROOT / "docs" / "performance.md").read_text()
