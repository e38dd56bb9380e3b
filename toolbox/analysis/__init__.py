"""Analysis of the loop: eq. (28) and the frequency responses of the loop's own blocks, frozen-theta stability,
discrete poles as modes (:mod:`~toolbox.analysis.frequency`)."""

from __future__ import annotations

from .frequency import (
    DOB_CHECK_CACHE_SIZE,
    MISMATCHED_POINTS,
    THETA_GRID_POINTS,
    check_dob_stability,
    check_loop_stability,
    closed_loop_poles,
    disturbance_to_error,
    dob_inner_loop_poles,
    eq28_gap,
    fit_alternating_decay,
    freq_response,
    frequency_grid,
    frozen_points,
    interconnected_a,
    loop_systems,
    pole_info,
    stability_margin,
    theta_grid,
    unstable_frozen_points,
)

__all__ = [
    "pole_info",
    "fit_alternating_decay",
    "frequency_grid",
    "freq_response",
    "loop_systems",
    "disturbance_to_error",
    "eq28_gap",
    "interconnected_a",
    "closed_loop_poles",
    "dob_inner_loop_poles",
    "stability_margin",
    "THETA_GRID_POINTS",
    "theta_grid",
    "check_loop_stability",
    "DOB_CHECK_CACHE_SIZE",
    "MISMATCHED_POINTS",
    "frozen_points",
    "unstable_frozen_points",
    "check_dob_stability",
]
