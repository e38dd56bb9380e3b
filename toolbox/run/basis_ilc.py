"""ILC with basis functions, the law ``bf`` of :mod:`toolbox.parts.ilc` (whose docstring states the update): the loop J
from the feedforward to y, J Psi without the lifted matrix, the norm-optimal step, and the convergence check over the
theta bounds.  :func:`toolbox.run.trials.run_trials` runs the trials.

This module sits above :mod:`toolbox.analysis` (it interconnects the loop's blocks with python-control).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np

from ..analysis.frequency import analysis_loop, interconnect, loop_systems, theta_grid
from ..parts.ilc import BasisConditionError, ILCSettings

__all__ = ["BasisLearning", "feedforward_loop", "basis_response", "basis_learning", "basis_convergence"]


def feedforward_loop(scenario, dob: bool, theta: float = 1.0) -> control.StateSpace:
    """J: the loop from the feedforward u_ff (at the plant input, inside u) to y, as python-control connects the
    loop's blocks (:mod:`toolbox.analysis`), on the plant theta P with the fixed model in the DOB (theta_m = 1).

    The DOB reads u, which includes u_ff: with an exact model it leaves u_ff alone (J = P S), and with theta != 1 it
    pulls J towards the model's below Q_d's bandwidth."""
    loop = analysis_loop(scenario, "none+dob" if dob else "none")
    op = {"theta": float(theta), "theta_m": 1.0, "switched": False}
    return interconnect(loop_systems(loop, op), ["u_ff"], ["y"])


def basis_response(scenario, psi: np.ndarray, dob: bool, theta: float = 1.0) -> np.ndarray:
    """J Psi, shape (N, n): every basis column run through :func:`feedforward_loop` from rest, without the N x N
    lifted J: one ``control.forced_response`` of n copies of J side by side (block-diagonal; 3.5x faster than a
    call per column on the EMPS, equal to 1e-20)."""
    sys = feedforward_loop(scenario, dob, theta)
    psi = np.asarray(psi, float)
    eye = np.eye(psi.shape[1])
    copies = control.ss(*(np.kron(eye, np.atleast_2d(m)) for m in (sys.A, sys.B, sys.C, sys.D)), sys.dt)
    T = np.arange(psi.shape[0]) * sys.dt
    return np.asarray(control.forced_response(copies, T, psi.T).outputs).reshape(psi.shape[1], -1).T


@dataclass(frozen=True)
class BasisLearning:
    """The norm-optimal basis-function update of one trial's reference (module docstring, law ``bf``).

    ``step(e)`` solves min ``||W_e^1/2 (e - J Psi dtheta)||^2`` + ``||W_d^1/2 dtheta||^2`` as the stacked least-squares
    problem (numpy's SVD), not by the normal equations, whose condition number is the square."""

    terms: tuple[str, ...]
    jpsi: np.ndarray = field(repr=False)      # J Psi (N, n)
    A: np.ndarray = field(repr=False)         # Psi^T J^T W_e J Psi
    Wd: np.ndarray = field(repr=False)        # diagonal
    condition: float = 1.0                    # of D A D, D = diag(A)^-1/2
    gain: float = 1.0
    weight_e: float = 1.0

    def step(self, e: np.ndarray) -> np.ndarray:
        """gamma L e: the change of theta_ff after a trial with error e."""
        we = np.sqrt(self.weight_e)
        lhs = np.vstack([we * self.jpsi, np.sqrt(self.Wd)])
        rhs = np.concatenate([we * np.asarray(e, float), np.zeros(self.A.shape[0])])
        return self.gain * np.linalg.lstsq(lhs, rhs, rcond=None)[0]


def basis_learning(scenario, settings: ILCSettings, psi: np.ndarray, dob: bool) -> BasisLearning:
    """The learning operator of law ``bf`` on the basis ``psi`` of one reference; refuses an ill-conditioned
    basis (:class:`BasisConditionError`, naming the terms and the singular values)."""
    terms = scenario.bf.terms
    jpsi = basis_response(scenario, psi, dob)
    norms = np.linalg.norm(jpsi, axis=0)
    dead = [t for t, n in zip(terms, norms) if not n > 0]
    if dead:
        raise BasisConditionError(f"ilc law 'bf': the term(s) {', '.join(dead)} are zero over this reference "
                                  "(J Psi has a zero column); expected terms the reference excites")
    sv = np.linalg.svd(jpsi / norms, compute_uv=False)
    condition = float((sv[0] / sv[-1]) ** 2) if sv[-1] > 0 else float("inf")
    if not condition <= settings.max_condition:
        raise BasisConditionError(
            f"ilc law 'bf': Psi^T J^T W_e J Psi for the terms {', '.join(terms)} has the condition number "
            f"{condition:.3g} (equilibrated) > ilc.max_condition = {settings.max_condition:.3g}: the reference does "
            "not tell these terms apart; drop a term or use a reference that excites them")
    A = settings.weight_e * (jpsi.T @ jpsi)
    Wd = settings.weight_dtheta * np.diag(np.diag(A))
    return BasisLearning(tuple(terms), jpsi, A, Wd, condition, settings.gain, settings.weight_e)


def basis_convergence(scenario, settings: ILCSettings, psi: np.ndarray, learning: BasisLearning,
                      dob: bool) -> dict[str, Any]:
    """The rate of theta_{j+1} - theta* = (I - gamma (A + W_d)^-1 B_theta)(theta_j - theta*) on a repeated task,
    B_theta = Psi^T J^T W_e J_theta Psi, for each frozen plant gain theta of :func:`toolbox.analysis.theta_grid`
    (``[method] bounds``; theta = 1 alone without them).  rho < 1 at every theta: the parameters converge on the
    plant theta P for any constant theta in the bounds (a theta that moves within the trial is not covered)."""
    A_wd = learning.A + learning.Wd
    rho = {}
    for th in theta_grid(scenario.method.bounds):
        B = settings.weight_e * (learning.jpsi.T @ basis_response(scenario, psi, dob, th))
        M = np.eye(A_wd.shape[0]) - learning.gain * np.linalg.solve(A_wd, B)
        rho[float(th)] = float(np.max(np.abs(np.linalg.eigvals(M))))
    worst = max(rho, key=rho.get)
    return {"sup": rho[worst], "theta_at_sup": worst, "w_at_sup": float("nan"), "holds": bool(rho[worst] < 1.0),
            "rho": rho, "condition": learning.condition}
