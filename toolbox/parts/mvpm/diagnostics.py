"""The multi-parameter VPM's run diagnostics (reported by its estimator block into ``Result.metrics``)."""

from __future__ import annotations

import numpy as np

from .model import model_of, true_parameters

#: The names of :func:`run_metrics` (the mvpm kind declares them: ``FeedforwardKind.metrics``, the columns of a
#: sweep's table); ``rms_parameter_error`` only where the true parameters exist (an empty cell elsewhere).
MVPM_METRIC_KEYS = ("at_bound_fraction", "zero_constraint_fraction", "held_fraction", "projected_fraction",
                    "max_zero_radius_theta_hat", "max_zero_radius_theta_m", "rms_parameter_error")


def mvpm_metrics(result) -> dict[str, float]:
    """:func:`run_metrics` of a :class:`~toolbox.run.simulate.Result`."""
    return run_metrics(result.signals, result.scenario)


def run_metrics(signals, scenario) -> dict[str, float]:
    """The model-validity diagnostics of an mvpm run: the share of samples with any parameter at a box
    bound (``at_bound_fraction``, as the single-gain VPM reports it), with the zero-radius constraint
    active, with theta held (no signal); the largest model-zero radius of theta_hat and of theta_m
    (Q may overshoot the polytope); the RMS parameter error where the true parameters exist
    (:func:`true_parameters`)."""
    sc = scenario
    mpm = model_of(sc)
    sig = signals
    th = np.column_stack([sig[f"theta_hat_{nm}"] for nm in mpm.names])
    tm = np.column_stack([sig[f"theta_m_{nm}"] for nm in mpm.names])

    def max_zero_radius(T):
        if mpm.m == 0:
            return 0.0
        b = mpm.df.b
        C = np.column_stack([np.asarray(c, float) * np.ones(T.shape[0])
                             for c in mpm.coefficients_at([T[:, j] for j in range(mpm.n)], b)])
        if mpm.m == 1:
            return float(np.max(np.abs(C[:, 1] / C[:, 0])))
        step = max(1, T.shape[0] // 2000)   # np.roots per sample: a subsample for long runs
        return float(max(np.max(np.abs(np.roots(row))) for row in C[::step]))

    out = {"at_bound_fraction": float(np.mean(sig["mvpm_at_bound"])),
           "zero_constraint_fraction": float(np.mean(sig["mvpm_zero_active"])),
           "held_fraction": float(np.mean(sig["mvpm_held"])),
           "projected_fraction": float(np.mean(sig["mvpm_projected"])),
           "max_zero_radius_theta_hat": max_zero_radius(th),
           "max_zero_radius_theta_m": max_zero_radius(tm)}
    true = true_parameters(sc, mpm, np.asarray(sig["theta_true"]))
    if true is not None:
        out["rms_parameter_error"] = float(np.sqrt(np.mean((th - true) ** 2)))
    return out
