"""Identification modes are estimator capabilities (issue 27, item 3): each EstimatorKind declares the
``[method] identification`` modes it runs and, for ``bias``, the fit it runs (a BiasFit); the estimator block
asks the kind instead of comparing names, and a mode a kind does not declare is refused by name."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from toolbox import paper, simulate
from toolbox.analysis.frequency import analysis_estimator
from toolbox.core import registry
from toolbox.errors import ModelError
from toolbox.parts.estimators import IDENTIFICATIONS, QP_BIAS, RLS_BIAS, RLSSettings, check_identification
from toolbox.parts.vpm import EstimatorBlock

PKG = Path(__file__).resolve().parent.parent / "toolbox"


@pytest.fixture
def twins():
    """Two plugin estimators: ``plain`` declares nothing (the default), ``rls_twin`` is RLS under another name,
    declaring the same modes and the same bias fit."""
    rls = registry.estimator_kind("rls")
    plain = registry.EstimatorKind("plain", registry.estimator_kind("closed_form").step)
    twin = registry.EstimatorKind("rls_twin", rls.step, RLSSettings, state_layout=rls.state_layout,
                                  continuous=rls.continuous, identifications=rls.identifications, bias_fit=RLS_BIAS)
    for k in (plain, twin):
        registry.register_estimator(k)
    yield plain, twin
    for k in (plain, twin):
        registry.unregister(k)


def test_the_built_in_kinds_declare_their_modes():
    kinds = {n: registry.estimator_kind(n) for n in ("seek", "closed_form", "qp", "rls")}
    assert kinds["seek"].identifications == kinds["closed_form"].identifications == ("level", "differenced")
    assert kinds["qp"].identifications == kinds["rls"].identifications == IDENTIFICATIONS
    assert kinds["qp"].bias_fit is QP_BIAS and kinds["rls"].bias_fit is RLS_BIAS
    assert kinds["seek"].bias_fit is None and kinds["closed_form"].bias_fit is None


def test_a_plugin_that_does_not_declare_runs_level_only_and_other_modes_are_refused_by_name(twins):
    assert registry.estimator_kind("plain").identifications == ("level",)
    check_identification("plain", "level")
    with pytest.raises(ModelError, match=r"estimator 'plain' cannot run identification = 'differenced'; the ones "
                                         r"that can: seek, closed_form, qp, rls, rls_twin$"):
        check_identification("plain", "differenced")
    with pytest.raises(ModelError, match=r"estimator 'seek' cannot run identification = 'bias'; the ones that can: "
                                         r"qp, rls, rls_twin$"):
        check_identification("seek", "bias")
    with pytest.raises(ModelError, match=r"method.identification = 'levels': expected one of level, differenced"):
        check_identification("rls", "levels")


def test_the_estimator_block_refuses_a_mode_its_kind_does_not_declare():
    """Through simulate: the scenario's own estimator (rls) may run bias, the one asked for (seek) may not."""
    sc = paper.scenario("fig5b").with_values({"duration": 1.0, "method.identification": "bias",
                                              "method.estimator": "rls"})
    with pytest.raises(ModelError, match=r"estimator 'seek' cannot run identification = 'bias'; the ones that can: "
                                         r"qp, rls"):
        simulate(sc, "vpm+dob", estimator="seek")
    with pytest.raises(ModelError, match=r"cannot run identification = 'bias'"):
        EstimatorBlock(kind="closed_form", settings=sc.estimator, bounds=sc.method.bounds, guard=0.0,
                       identification="bias", model=sc.model_tf)


def test_a_declared_fit_runs_the_bias_mode_whatever_the_kind_is_called(twins):
    """RLS under another name, declaring RLS's modes and fit, gives RLS's bias-mode run bit for bit: the mode is
    dispatched by the declaration, not by the name (both with RLS's default settings)."""
    sc = paper.scenario("fig5b").with_values({"duration": 2.0, "method.identification": "bias",
                                              "method.estimator": "rls",
                                              "disturbance": {"kind": "constant", "value": 0.01}})
    a = simulate(sc, "vpm+dob", estimator="rls")
    b = simulate(sc, "vpm+dob", estimator="rls_twin")
    np.testing.assert_array_equal(a.theta_hat, b.theta_hat)
    np.testing.assert_array_equal(a.y, b.y)


def test_the_analysis_builds_with_an_estimator_that_runs_the_scenarios_mode():
    base = paper.scenario("fig5b")
    assert analysis_estimator(base) == "seek"   # the scenario's own runs level
    bias = base.with_values({"method.identification": "bias", "method.estimator": "qp"})
    assert analysis_estimator(bias) == "qp"
    assert analysis_estimator(base.with_values({"method.estimator": None})) == "seek"   # the first that can


#: A comparison of an estimator's name with a literal: ``kind == "rls"``, ``estimator not in (None, "rls", ...)``.
_NAME_DISPATCH = re.compile(r"""\b(kind|estimator|est)\s*(==|!=|in|not\s+in)\s*\(?\s*(None\s*,\s*)?"""
                            r"""['"](seek|closed_form|qp|rls)['"]""")
#: Where names are data (a study's list of runs and the rows it plots).
_NAMES_AS_DATA = ("toolbox.studies.",)


def test_the_machinery_asks_the_estimator_kind_instead_of_comparing_names():
    offenders = []
    for f in PKG.rglob("*.py"):
        mod = ".".join(f.relative_to(PKG.parent).with_suffix("").parts)
        if not mod.startswith(_NAMES_AS_DATA) and _NAME_DISPATCH.search(f.read_text()):
            offenders.append(mod)
    assert offenders == []
    assert _NAME_DISPATCH.search('if self.kind == "rls":') and _NAME_DISPATCH.search(
        'self.estimator not in (None, "rls", "qp")')   # the check can fail
