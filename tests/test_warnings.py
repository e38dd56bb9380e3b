"""Warnings that name the problem (issue 32, item 4; toolbox.run.diagnostics): each check fires where the run shows
the trouble, computed here independently from the run's signals, and stays quiet where it does not.

The "silent trouble" points of the issue are the resonant servo of ``toolbox.studies.own_plant``: theta on the input
sends theta_hat to the wrong bound, theta on the output with the "pre" order makes u_ff ring."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import toolbox
from toolbox.errors import BoundWarning, RingingWarning, RunWarning, TrackingLossWarning
from toolbox.run import diagnostics as D
from toolbox.run.batch import batch_metrics
from toolbox.studies import own_plant

ROOT = Path(__file__).resolve().parent.parent


def _run(sc, method, **kw):
    """simulate, with every warning it issued (recorded, not shown)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = toolbox.simulate(sc, method, **kw)
    return res, [w for w in caught if issubclass(w.category, RunWarning)]


def _startup(res) -> int:
    """5 time constants of the slowest pole of the run's feedforward filter, in samples (from its tf, here)."""
    F, _ = next(b.nominal_feedforward() for b in res.loop.blocks if b.nominal_feedforward() is not None)
    radius = max(abs(np.roots(np.asarray(F.den[0][0], float))))
    return math.ceil(5 / -math.log(radius))


def test_bound_warning_names_the_wrong_bound_on_the_resonant_servo():
    """theta on the input of the resonant servo: theta_hat sits at the lower bound 0.8 while the true theta is
    1 .. 1.25, for about a third of the run; the warning says so, with the share and the bound."""
    sc = own_plant.scenario(**{"plant.theta_acts_on": "input"})
    res, caught = _run(sc, "vpm+dob")
    lo, hi = sc.method.bounds.lo, sc.method.bounds.hi
    at_lo = np.mean(np.abs(res.theta_hat - lo) <= 1e-9 * (hi - lo))
    assert at_lo > D.BOUND_SHARE and res.theta_true.min() >= 1.0   # the trouble, from the signals
    bound = [w for w in caught if w.category is BoundWarning]
    assert len(bound) == 1
    msg = str(bound[0].message)
    assert "lower bound 0.8" in msg and f"{100 * at_lo:.3g} % at the lower bound" in msg
    assert "inside the bounds at 100 % of those samples" in msg
    assert "theta_at_bound" in [f.code for f in res.warnings]


def test_bound_warning_is_not_given_for_a_method_that_does_not_use_the_estimate():
    """Beside fixed+dob the seek only observes: its theta_hat at a bound is no problem of that run."""
    res, caught = _run(own_plant.scenario(**{"plant.theta_acts_on": "input"}), "fixed+dob")
    assert res.metrics["at_bound_fraction"] > D.BOUND_SHARE and caught == [] and res.warnings == ()


def test_ringing_warning_on_the_resonant_servo_with_theta_on_the_output():
    """theta on the output with the "pre" order: |u_ff| after the inverse's start-up is four orders above what the
    fixed inverse commands there; the "post" order removes it (and the warning)."""
    sc = own_plant.scenario(**{"plant.theta_acts_on": "output"})
    res, caught = _run(sc, "vpm+dob")
    fixed, _ = _run(sc, "fixed")
    k0 = _startup(res)
    peak, steady = np.abs(res.u_ff[k0:]).max(), np.abs(fixed.u_ff[k0:]).max()
    assert peak > D.RINGING_RATIO * steady / sc.method.bounds.lo   # the trouble, from the two runs' signals
    ring = [w for w in caught if w.category is RingingWarning]
    assert len(ring) == 1 and f"{peak:.4g}" in str(ring[0].message) and f"{steady:.4g}" in str(ring[0].message)
    post, caught_post = _run(sc.with_values({"method.inverse_order": "post"}), "vpm+dob")
    assert np.abs(post.u_ff[k0:]).max() < 2 * steady
    assert not [w for w in caught_post if w.category is RingingWarning]


@pytest.mark.parametrize("case", ["fig5a", "fig5b"])
def test_the_paper_start_up_kick_is_not_ringing(case):
    """The paper's u_ff(0) of about 700 against a steady 3.14 is the inverse's start-up, not ringing: neither the
    fixed nor the VPM feedforward gives the warning on Figs. 5(a), 5(b)."""
    for method in ("fixed", "fixed+dob", "vpm+dob"):
        res, caught = _run(toolbox.paper.scenario(case), method)
        assert abs(res.u_ff[0]) > 100 and caught == [], (method, [str(w.message) for w in caught])


def test_ringing_fires_on_fig5d_with_the_pre_order_and_not_with_post():
    """A finding, not a wish: on Fig. 5(d) the seek's theta_hat jumps between its bounds and the VPM's u_ff reaches
    about 1.3e4 after the start-up (the fixed inverse commands 5.1 there); "post" keeps it near 5."""
    sc = toolbox.paper.scenario("fig5d")
    res, caught = _run(sc, "vpm+dob")
    k0 = _startup(res)
    assert np.abs(res.u_ff[k0:]).max() > 1e3
    assert RingingWarning in [w.category for w in caught]
    post, caught = _run(sc.with_values({"method.inverse_order": "post"}), "vpm+dob")
    assert np.abs(post.u_ff[k0:]).max() < 10 and RingingWarning not in [w.category for w in caught]


def test_tracking_loss_warning():
    """An actuator limit far below what the move needs: y cannot follow r, RMS e is most of RMS(r - r(0)); without
    the limit the same run gives no warning (and neither does no feedforward on the paper's case)."""
    sc = toolbox.paper.scenario("fig5b").with_values({"duration": 8.0, "actuator.limit": 0.05,
                                                      "method.estimator": None})
    res, caught = _run(sc, "fixed")
    r0 = res.r - res.r[0]
    share = res.metrics["rms_e"] / np.sqrt(np.mean(r0 ** 2))
    assert share > D.TRACKING_LOSS_SHARE
    lost = [w for w in caught if w.category is TrackingLossWarning]
    assert len(lost) == 1 and f"{share:.3g} of the reference's RMS" in str(lost[0].message)
    _, caught = _run(toolbox.paper.scenario("fig5b"), "none")
    assert caught == []


def test_warning_classes_can_be_filtered_and_carry_their_code():
    assert all(issubclass(c, RunWarning) and issubclass(c, UserWarning) for c in D.WARNING_CODES.values())
    assert {c.code: c for c in (BoundWarning, RingingWarning, TrackingLossWarning)} == D.WARNING_CODES
    sc = own_plant.scenario(**{"plant.theta_acts_on": "input"})
    with warnings.catch_warnings():
        warnings.simplefilter("error", BoundWarning)
        with pytest.raises(BoundWarning):
            toolbox.simulate(sc, "vpm+dob")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", RunWarning)
        warnings.simplefilter("ignore", toolbox.errors.IdentificationWarning)
        toolbox.simulate(sc, "vpm+dob")   # silenced by its base class


def test_batch_warning_codes_equal_the_per_run_ones():
    """A sweep's warnings column comes from the batch (the metrics it has and the peak of |u_ff| past the
    start-up): the same codes as ``Result.warnings`` of each point run on its own."""
    base = own_plant.scenario()
    points = [{"plant.theta_acts_on": acts, "plant.theta.after": after, "method.inverse_order": order}
              for acts in ("input", "output") for after in (1.0, 1.25) for order in ("pre", "post")]
    methods = ["fixed+dob", "vpm", "vpm+dob"]
    got = batch_metrics(base, points, methods, warnings=True)
    seen = set()
    for point, per_method in zip(points, got):
        for method, metrics in zip(methods, per_method):
            res, _ = _run(base.with_values(point), method)
            assert metrics["warnings"] == " ".join(f.code for f in res.warnings), (point, method)
            seen.update(metrics["warnings"].split())
    assert seen == {"theta_at_bound", "u_ff_ringing"}   # the grid exercises both


def test_cli_prints_the_warnings_and_metrics_json_records_them(tmp_path):
    """One ``warning: Class: message`` line each on stderr; metrics.json (strict JSON) lists code and message."""
    path = tmp_path / "servo.toml"
    path.write_text(own_plant.scenario(**{"plant.theta_acts_on": "output"}).to_toml())
    p = subprocess.run([sys.executable, "-m", "toolbox", "run", str(path), "--methods", "fixed+dob,vpm+dob",
                        "--out", str(tmp_path / "out"), "--no-plot"], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert any(line.startswith("warning: RingingWarning: resonant_servo: vpm+dob: |u_ff| reached")
               for line in p.stderr.splitlines()), p.stderr

    def reject(c):
        raise ValueError(c)

    m = json.loads((tmp_path / "out" / "metrics.json").read_text(), parse_constant=reject)
    assert m["methods"]["fixed+dob"]["warnings"] == []
    (w,) = m["methods"]["vpm+dob"]["warnings"]
    assert w["code"] == "u_ff_ringing" and w["message"].startswith("resonant_servo: vpm+dob: |u_ff| reached")


@pytest.mark.parametrize("case", ["fig5b", "fig5d"])
def test_the_warnings_page_table_is_the_code_s(case):
    """docs/warnings.md's table (studies/warnings_table.py) recomputed for two cases: a stale page fails."""
    import warnings as w

    from .readme_tables import doc_block

    lines = [ln for ln in doc_block("docs/warnings.md", "warnings-table").splitlines() if ln.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for ln in lines[2:]:
        cells = dict(zip(header, (c.strip() for c in ln.strip("|").split("|"))))
        rows[(cells["case"], cells["inverse_order"], cells["method"])] = cells
    with w.catch_warnings():
        w.simplefilter("ignore")
        fresh = own_plant.warning_measures([case])
    assert len(fresh) == 4
    for row in fresh:
        shown = rows[(row["case"], row["inverse_order"], row["method"])]
        assert shown["warnings"] == row["warnings"]
        for k in ("bound_share", "ringing_ratio", "tracking_share"):
            if math.isnan(row[k]):
                assert shown[k] == "nan"
            else:
                assert float(shown[k]) == pytest.approx(row[k], rel=5e-4), (row, k)
