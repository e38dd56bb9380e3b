"""The files of ``python -m toolbox learn`` and ``python -m toolbox machine``: what the learner and the machine
exchange (and nothing else).

``learn SCENARIO --log LOG.csv --out DIR [--law LAW] [--state DIR]`` writes

    DIR/u_ff.csv        header u_ff, then one row per log sample (%.17g: the values read back bit for bit)
    DIR/report.md       the trial's RMS and max e, the predicted next RMS e, theta_ff with its named gains (bf)
    DIR/state/          the learner's state (toolbox.learning.state), for the next call's --state DIR/state
    DIR/manifest.json   versions, the scenario's hash, the log's and the feedforward's SHA-256, the law

``machine SCENARIO [--ff u_ff.csv] --log OUT.csv [--seed S] [--dob]`` writes OUT.csv and OUT.json (the log format).
Paths given on the command line are the user's own choice; the table files a scenario names follow the trust
rules (docs/trust.md).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from ..core import jsonio
from ..core.log import write_log
from ..run.output import manifest
from .learn import Learned, learn
from .machine import run_machine
from .state import write_state

__all__ = ["learn_to_dir", "machine_to_log", "write_u_ff"]


def write_u_ff(path: str | Path, u_ff: np.ndarray) -> Path:
    """``u_ff.csv``: a header ``u_ff`` and one value a row with 17 significant digits."""
    path = Path(path)
    np.savetxt(path, np.asarray(u_ff, float), fmt="%.17g", header="u_ff", comments="")
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def learn_to_dir(scenario: Any, log: str | Path, out: str | Path, law: str | None = None,
                 state: str | Path | None = None) -> tuple[Learned, dict[str, Path]]:
    """:func:`toolbox.learn` on the log file, and its files in ``out`` (module docstring)."""
    got = learn(scenario, log, law=law, state=state)
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    paths = {"u_ff": write_u_ff(d / "u_ff.csv", got.u_ff)}
    paths["report"] = d / "report.md"
    paths["report"].write_text(got.report)
    paths["state"] = write_state(d / "state", got.state)
    paths["manifest"] = d / "manifest.json"
    log = Path(log)
    extra = {"command": "learn", "law": got.law, "trial": got.state.trial, "scenario_hash": got.state.scenario_hash,
             "log": {"path": str(log), "sha256": _sha(log)}, "u_ff": {"sha256": _sha(paths["u_ff"])},
             "rms_e": got.rms_e, "max_abs_e": got.max_abs_e, "predicted_rms_e": got.predicted_rms_e,
             "theta_ff": got.theta_ff, "state_from": str(state) if state is not None else None}
    paths["manifest"].write_text(jsonio.dumps(manifest([], extra), indent=2, default=str) + "\n")
    return got, paths


def machine_to_log(scenario: Any, log: str | Path, ff: str | Path | None = None, seed: int | None = None,
                   dob: bool = False):
    """One machine trial (:func:`toolbox.learning.run_machine`) written to ``log`` (and its .json)."""
    lg = run_machine(scenario, ff, seed=seed, dob=dob)
    return lg, write_log(log if str(log).endswith(".csv") else Path(log) / "log.csv", lg)
