"""A machine in another process: ``python -m toolbox machine SCENARIO --ff u_ff.csv --log OUT.csv``.

It runs the scenario's *true* plant (whatever its kind: an ODE with friction, an encoder's quantisation, the
scenario's noise on y, drawn afresh from ``seed``) under the scenario's controller, with

    u = C[e] + u_ff (+ u_d of the DOB, with ``dob``)

where u_ff is the file's (one value a sample, replayed by the ``table`` feedforward,
:mod:`toolbox.parts.feedforward`), 0 without one, and writes what a drive's logger would: the log format of
:mod:`toolbox.sysid.log` (``t``, ``r``, ``y`` as measured, ``u`` as applied, ``u_ff``, ``w`` = 0) with a
sidecar recording the seed, the DOB flag and the feedforward file's SHA-256.  The learner
(:func:`toolbox.learn`) and the machine share nothing but files; the machine's scenario may differ from the
learner's model (mass, friction, offsets).  The scenario's estimator, if any, is not run (a machine's loop is
its controller, its feedforward and its DOB).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from ..assembly.validate import load_scenario
from ..core.log import Log
from ..core.signals import read_table
from ..run.output import scenario_hash
from ..run.simulate import simulate

__all__ = ["run_machine"]


def run_machine(scenario: Any, ff: str | Path | np.ndarray | None = None, *, seed: int | None = None,
                dob: bool = False) -> Log:
    """One trial of the machine (module docstring); ``ff`` a table file's path or the N values."""
    sc = load_scenario(scenario)
    N = sc.N
    values: dict[str, Any] = {"method.estimator": None}
    if seed is not None and sc.noise is not None:
        values["noise.seed"] = int(seed)
    meta: dict[str, Any] = {"machine": sc.name, "scenario_hash": scenario_hash(sc), "seed": seed, "dob": bool(dob),
                            "ff": None}
    if ff is None:
        u_ff = np.zeros(N)
        method = "none"
    else:
        if isinstance(ff, (str, Path)):
            path = Path(ff)
            u_ff = read_table(path, "--ff", N, f" (one u_ff per sample: N = duration/Ts = {N})")
            meta["ff"] = {"file": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
        else:
            u_ff = np.asarray(ff, float)
        values["feedforward"] = {"values": u_ff}
        method = "table"
    res = simulate(sc.with_values(values), method + ("+dob" if dob else ""))
    return Log(t=np.asarray(res.t, float), y=np.asarray(res.y_meas, float), u=np.asarray(res.u, float),
               r=np.asarray(res.r, float), u_ff=np.asarray(u_ff, float), w=np.zeros(N), Ts=float(sc.Ts),
               meta={"Ts": float(sc.Ts), **meta})
