"""The toolbox against the independent reference of Figs. 1-3 (``reference_vpm_loop.py``).

The reference builds its own r (38), theta (40)-(42), d (43), switch (45), inverse (7) and Q (44) from
the paper's printed numbers and runs every block as a plain difference equation; it imports nothing
from the toolbox.  Here both run the same case and method and must agree sample by sample on e, u,
theta_hat (and u_ff, u_d, theta_m where they exist) to :data:`AGREE_RTOL` of the signal's peak, and the seek
decisions taken at a margin near rounding (``ties``) must be exactly those of :data:`EXPECTED_TIES` (one).

Measured at the commit that added this file: every comparison below agrees bit for bit (difference
0.0), on x86_64 with casadi 3.8.2; the tolerance leaves room for another platform's rounding.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.parts.estimators import SeekSettings

from . import reference_vpm_loop as ref

#: e, u and theta_hat of the two implementations, relative to the signal's peak (the issue's bound).
AGREE_RTOL = 1e-9
DURATION = 40.0   # the paper's horizon: every Fig. 5 case in full

FIG5_CASES = ("fig5a", "fig5b", "fig5c", "fig5d", "fig5e", "fig5c_caption", "fig5d_caption")
#: (method, estimator, seek settings): the issue's list; the seek without random restarts (h = 0)
METHODS = (
    ("none", None, None), ("fixed", None, None), ("fixed+dob", None, None),
    ("vpm", "closed_form", None), ("vpm+dob", "closed_form", None),
    ("vpm", "seek", {"h": 0}), ("vpm+dob", "seek", {"h": 0}),
    ("oracle", None, None), ("oracle+dob", None, None), ("oracle_raw", None, None), ("oracle_raw+dob", None, None),
)
#: Methods where 1/theta enters F (and the DOB): run in both inverse orders.
THETA_METHODS = ("vpm", "vpm+dob", "oracle", "oracle+dob", "oracle_raw", "oracle_raw+dob")


def _seek(overrides) -> dict:
    """Every seek setting, spelled out for both sides: the toolbox's defaults with ``overrides``."""
    return dict(dataclasses.asdict(SeekSettings()), **(overrides or {}))


def _toolbox(case: str, method: str, estimator, seek, **values):
    sc = paper.scenario(case)
    values = dict(values, duration=DURATION)
    if estimator is None:
        values["method.estimator"] = None
    for k, v in _seek(seek).items():
        values[f"estimator.seek.{k}"] = v
    return simulate(sc.with_values(values), method, estimator=estimator)


def _reference(case: str, method: str, estimator, seek, **kw):
    ff, dob = method.split("+")[0], method.endswith("+dob")
    return ref.run_case(case, DURATION, ff, dob, estimator=estimator, seek_settings=_seek(seek), **kw)


#: Seek decisions taken at a rounding margin, found and expected (the issue expected none).  With the seek_tuning
#: defaults (m = 15 start values on an even grid) the line (40) meets a genuine tie on Fig. 5(a): at k = 6775
#: theta(k-1) = 1.2705714 and the grid value 1.2714286 are equidistant from y / phi = 1.271 to 2 ulp
#: (|eps| differs by 4.7e-15).  Both implementations take the same branch and agree bit for bit there; another
#: platform's rounding could take the other and part by up to kappa in theta from that sample on.
EXPECTED_TIES = {("fig5a", "seek"): [(6775, "start argmin")]}


def _disagreements(res, out, label: str, expected_ties=()) -> list[str]:
    bad = []
    for sig in ("e", "u", "u_ff", "u_d", "theta_hat", "theta_m"):
        if sig not in res.signals:
            continue
        a, b = out[sig], res.signals[sig]
        peak = float(np.max(np.abs(b)))
        diff = float(np.max(np.abs(a - b)))
        if not diff <= AGREE_RTOL * max(peak, 1e-300):
            k = int(np.argmax(np.abs(a - b)))
            bad.append(f"{label}: {sig} differs by {diff:.3e} (peak {peak:.3e}), first worst at k = {k}")
    if out["ties"].where != list(expected_ties):
        bad.append(f"{label}: {out['ties'].count} seek decision(s) at a rounding margin: {out['ties'].where[:5]}; "
                   f"expected {list(expected_ties)}")
    return bad


@pytest.mark.parametrize("case", FIG5_CASES)
def test_whole_loop_matches_the_independent_reference_on_every_fig5_case(case):
    """Figs. 1-3 on every Fig. 5 case (text and caption readings): none, fixed, fixed+dob, vpm and vpm+dob with
    the bounded closed form and with the seek (Algorithm 1, (18)-(20), h = 0), and the oracle references with
    and without the DOB, each F(z, theta) in both inverse orders (21)."""
    bad = []
    for method, est, seek in METHODS:
        orders = ("pre", "post") if method in THETA_METHODS else ("pre",)
        for order in orders:
            res = _toolbox(case, method, est, seek, **{"method.inverse_order": order})
            out = _reference(case, method, est, seek, order=order)
            label = f"{case} {method} ({est or '-'}, {order})"
            bad += _disagreements(res, out, label, EXPECTED_TIES.get((case, est), ()))
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("label, values, kw, methods", [
    ("seek with random restarts (h = 250, seed 0)", {}, {}, (("vpm+dob", "seek", {}),)),
    ("seek, difference_sign reading of (19)", {}, {},
     (("vpm+dob", "seek", {"h": 0, "update": "difference_sign"}),
      ("vpm", "seek", {"h": 0, "update": "difference_sign"}))),
    ("seek with a binding increment bound and more steps", {}, {},
     (("vpm+dob", "seek", {"h": 0, "kappa": 5e-3, "xi_max": 0.012, "n_max": 9, "m": 3}),)),
    ("QS driven by u - u_d", {"method.qs_input": "u_minus_ud"}, {"qs_input": "u_minus_ud", "minus_ud_as_sum": True},
     (("vpm+dob", "seek", {"h": 0}), ("vpm+dob", "closed_form", None))),
    ("QS as the parallel loop of Fig. 2", {"method.qs_input": "parallel_loop"}, {"qs_input": "parallel_loop"},
     (("vpm+dob", "seek", {"h": 0}), ("vpm", "closed_form", None))),
    ("actuator limit |u| <= 20", {"actuator": {"limit": 20.0}}, {"limit": 20.0},
     (("fixed+dob", None, None), ("vpm+dob", "closed_form", None), ("vpm+dob", "seek", {"h": 0}))),
    ("actuator rate limit 5000/s", {"actuator": {"rate_limit": 5000.0}}, {"rate_limit": 5000.0},
     (("fixed+dob", None, None), ("vpm+dob", "closed_form", None))),
    ("theta on the plant input", {"plant.theta_acts_on": "input"}, {"acts_on": "input"},
     (("vpm+dob", "closed_form", None), ("oracle", None, None))),
])
def test_loop_variants_match_the_independent_reference(label, values, kw, methods):
    """The modelling alternatives docs/paper.md's table makes selectable, each against the reference on Fig. 5(d)
    (theta (41) with the disturbance (43), where QS inputs differ most) over the full 40 s."""
    bad = []
    for method, est, seek in methods:
        for order in ("pre", "post"):
            res = _toolbox("fig5d", method, est, seek, **values, **{"method.inverse_order": order})
            out = _reference("fig5d", method, est, seek, order=order, **kw)
            bad += _disagreements(res, out, f"{label}: {method} ({est or '-'}, {order})")
    assert not bad, "\n".join(bad)


def test_qp_estimator_with_window_and_weight_matches_the_reference():
    """The exact constrained QP (windowed least squares with a weight on theta - theta(k-1)) in the loop."""
    bad = []
    for rho, window in ((0.0, 1), (1e-6, 5)):
        res = _toolbox("fig5b", "vpm+dob", "qp", None, **{"estimator.qp.rho": rho, "estimator.qp.window": window})
        out = _reference("fig5b", "vpm+dob", "qp", None, qp=(rho, window))
        bad += _disagreements(res, out, f"qp rho = {rho}, window = {window}")
    assert not bad, "\n".join(bad)


def test_the_reference_is_sensitive_to_what_it_checks():
    """The comparison can fail: a kappa 1e-4 larger, the other inverse order, or the other QS input move e by
    far more than the tolerance (measured 5e-4, 7e-4 and 5e-3 of the peak of e on Fig. 5(b))."""
    res = _toolbox("fig5b", "vpm+dob", "seek", {"h": 0})
    for kw in ({"seek_settings": _seek({"h": 0, "kappa": 1.0001e-3})},
               {"seek_settings": _seek({"h": 0}), "order": "post"},
               {"seek_settings": _seek({"h": 0}), "qs_input": "u_minus_ud"}):
        out = ref.run_case("fig5b", DURATION, "vpm", True, estimator="seek", **kw)
        assert np.max(np.abs(out["e"] - res.e)) > 1e3 * AGREE_RTOL * np.max(np.abs(res.e)), kw


def test_qs_u_minus_ud_amplifies_one_rounding_of_its_input():
    """Why the u - u_d comparison drives the reference's QS with u_fb + u_ff: the two are the same number to
    one rounding, yet with qs_input = "u_minus_ud" and the closed form on Fig. 5(d) the loop carries that
    rounding up to ~2e-8 in theta_hat over 40 s (theta is weakly identifiable there, toolbox/parts/vpm.py), so no
    implementation can be held to 1e-9 on the other's arithmetic.  Measured: 2.3e-8 (difference form) against
    0.0 (sum form, the toolbox's arithmetic)."""
    kw = dict(estimator="closed_form", qs_input="u_minus_ud")
    a = ref.run_case("fig5d", DURATION, "vpm", True, minus_ud_as_sum=False, **kw)
    b = ref.run_case("fig5d", DURATION, "vpm", True, minus_ud_as_sum=True, **kw)
    res = _toolbox("fig5d", "vpm+dob", "closed_form", None, **{"method.qs_input": "u_minus_ud"})
    spread = float(np.max(np.abs(a["theta_hat"] - b["theta_hat"])))
    assert 1e-10 < spread < 1e-6
    assert float(np.max(np.abs(b["theta_hat"] - res.theta_hat))) <= AGREE_RTOL * float(np.max(res.theta_hat))
