"""Learning on a machine from its logs (issue 29): one offline ILC step from a trial's log
(:func:`~toolbox.learning.learn.learn`), the learner's state between trials (:mod:`~toolbox.learning.state`),
and a machine simulated in another process that replays a feedforward file and logs the trial
(:mod:`~toolbox.learning.machine`)."""

from __future__ import annotations

from .learn import Learned, learn, learner_scenario
from .machine import run_machine
from .state import LearnState, StateError, read_state, write_state

__all__ = ["LearnState", "Learned", "StateError", "learn", "learner_scenario", "read_state", "run_machine",
           "write_state"]
