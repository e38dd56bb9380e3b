"""Results that speak python-control and pandas (issue 21, interop): Result.to_timeresponse(), Result.to_pandas(),
toolbox.read_sweep() and the sweep's Parquet table."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import toolbox
from toolbox import paper, simulate
from toolbox.run.sweep import Sweep, run_sweep


@pytest.fixture(scope="module")
def res():
    return simulate(paper.scenario("fig5b").with_values({"duration": 2.0}), "vpm+dob", estimator="closed_form")


def test_to_timeresponse_is_a_python_control_response_of_the_run(res):
    """Time, outputs y and e, inputs u, u_ff, u_d, the named states at the N sample times, the trace labelled by
    the method; its own to_pandas() and plot() work."""
    import control
    from matplotlib.figure import Figure  # noqa: F401  (Agg: no screen)

    tr = res.to_timeresponse()
    assert isinstance(tr, control.TimeResponseData)
    N = len(res.t)
    np.testing.assert_array_equal(tr.time, res.t)
    assert tr.output_labels == ["y", "e"] and tr.input_labels == ["u", "u_ff", "u_d"]
    assert tr.ntraces == 1
    np.testing.assert_array_equal(tr.outputs[0, 0], res.y)
    np.testing.assert_array_equal(tr.outputs[1, 0], res.e)
    np.testing.assert_array_equal(tr.inputs[2, 0], res.u_d)
    assert tr.states.shape == (res.states.shape[1], 1, N)   # x(0) .. x(N-1)
    np.testing.assert_array_equal(tr.states[:, 0], res.states[:N].T)
    assert "plant.lti[0]" in tr.state_labels and "estimator.theta" in tr.state_labels
    assert tr.trace_labels == ["vpm+dob"]
    frame = tr.to_pandas()
    assert len(frame) == N and {"y", "e", "u"} <= set(frame.columns)
    import matplotlib

    matplotlib.use("Agg")
    tr.plot()


def test_to_pandas_has_every_signal_as_a_float_column_by_time(res):
    frame = res.to_pandas()
    assert frame.index.name == "t" and len(frame) == len(res.t)
    assert set(frame.columns) == set(res.signals)
    assert all(dtype == np.float64 for dtype in frame.dtypes)
    np.testing.assert_array_equal(frame["theta_hat"].to_numpy(), res.theta_hat)
    assert frame.attrs["method"] == "vpm+dob"


def test_read_sweep_gives_a_typed_frame_and_the_parquet_equals_the_csv(tmp_path):
    sw = Sweep.from_dict({"base": "fig5b", "methods": ["fixed", "vpm+dob"], "estimator": "closed_form",
                          "axes": {"duration": [1.0], "plant.theta.amplitude": [0.05, 0.1, 0.2]}})
    run_sweep(sw, tmp_path / "s", workers=1, progress=False)
    assert (tmp_path / "s" / "results.parquet").is_file()
    frame = toolbox.read_sweep(tmp_path / "s")
    assert len(frame) == 6 and frame["point"].dtype == np.int64 and str(frame["method"].dtype) == "string"
    assert frame["rms_e"].dtype == np.float64 and frame["plant.theta.amplitude"].dtype == np.float64
    (tmp_path / "s" / "results.parquet").unlink()
    from_csv = toolbox.read_sweep(tmp_path / "s")
    pd.testing.assert_frame_equal(from_csv.reset_index(drop=True), frame.reset_index(drop=True))
    # the fixed rows carry no theta metrics: NaN, not an empty string
    assert frame.loc[frame["method"] == "fixed", "rms_theta_error"].isna().all()
