"""A multi-parameter variable parameter model: Pv(z, theta) with a vector theta (the paper's future work).

The paper's Pv = theta P (eq. (13)) has one gain.  A single gain cannot describe a change of the
numerator's *shape*, as in Fig. 5(e) where P -> P' (45) moves the zero from -0.997 to -0.47: the
single-gain estimate then explains y by a wrong gain, often at a bound.  Here each chosen
numerator coefficient of (35) gets its own gain::

    Pv(z, theta) = (c_0 z^m + c_1 z^(m-1) + ... + c_m) / (a_0 z^n + ... + a_n),
    c_i = theta_j b_i  if b_i is the j-th chosen parameter, else c_i = b_i,

so theta = 1 is the model P and theta_j = theta for all j (every coefficient chosen) is the
paper's single gain on the output.  The denominator stays fixed: varying it would make y
non-linear in theta (output error) or bias the fit with noise (equation error).

Identification (``[mvpm]``; per sample, inside the rolled loop)
---------------------------------------------------------------
y is linear in theta: ``y(k) = phi_0(k) + sum_j theta_j phi_j(k)`` with regressors
``phi_j = (beta_i q_i(z) / (z^d A))[u]`` (q_i the numerator basis, below) from one filter
``v = (1/A)[u]`` (in the z basis ``phi_j(k) = b_i v(k - d - i)``, d = n - m >= 1: known at k before
u(k)), driven by the measured plant input (QS's ``u``; ``u_minus_ud`` as in :mod:`toolbox.parts.vpm`).
theta(k) solves the box-constrained windowed least-squares QP::

    min  1/2 sum_{l<W} (y(k-l) - phi_0(k-l) - phi(k-l)' theta)^2 + rho/2 s_W |theta - theta(k-1)|^2
    s.t. lo_j <= theta_j <= hi_j,
         sgn(c_0) c_0 R^m >= sum_{i>=1} |c_i| R^(m-i)          (2^m linear inequalities)

where H_W is the window's Gram matrix and s_W = theta(k-1)' H_W theta(k-1) / ``|theta(k-1)|^2`` its
curvature along the current parameters (the energy of the predicted output per unit theta), so
``rho`` is relative to the data in the direction that sets the gain (``rho > 0`` keeps the QP
strictly convex when the regressors are collinear, as for a slow reference, and pulls an
unidentifiable direction to its last value).  Scaling by the trace of H_W instead froze the gain
where the coefficients nearly cancel (the study's lead plant in the z basis, b_1 = -0.98 b_0: the
trace is the energy of the difference direction, the gain's is 10^-4 of it, and the estimate
stayed at 1.03 while theta(k) swept 0.9 to 1.1).

The numerator basis (``basis``) matters for conditioning.  In the z basis a gain scales each
coefficient b_i of (35); where the coefficients nearly cancel (an integrating plant with a slow zero,
B = b_0 (z - 0.98)) the DC gain is their small difference and the regressors are nearly collinear.
The ``"delta"`` basis writes B = sum_i beta_i (z - 1)^(m-i), so beta_m = B(1) carries the DC gain by
itself: a gain per delta coefficient is the same model family shifted to a better-conditioned
parameterisation (see :class:`MVPMSettings` for the measurements behind the default).

The last constraint (c_i the z-coefficients, linear in theta in either basis) is sufficient
(Rouche's theorem: ``|c_0 z^m|`` > ``|sum c_i z^(m-i)|`` on ``|z|`` = R) for every zero of the model to lie
inside the radius R = ``zero_radius`` < 1, and exact for m = 1 (``|c_1|`` <= R ``|c_0|``); it keeps the
frozen-theta inverse F(z, theta) stable.  While the window carries no signal (sqrt(tr H_W) < guard) theta
is held.

The solve is CasADi's own SX graph (nothing in the loop calls Python): an **unrolled active-set
enumeration**.  For a strictly convex QP the optimum is the equality-constrained minimiser of
some set of at most n linearly independent active constraints, so the feasible candidate of
least cost over every such set is the exact optimum; with n <= 3 parameters and at most 2^m + 2n
constraints that is at most a few hundred small closed-form solves.  :func:`osqp_reference` solves
the same QP with OSQP from Python (the check and the benchmark).

Feedforward and DOB
-------------------
The identification model is output-side: y(k) = sum_i c_i(k) v(k - d - i) with v = (1/A)[u], the
gains applied at the output sample (as the paper's theta acts on y).  Its exact inverse with preview d
is the time-varying recursion ``c_0(k) v(k) = r(k + d) - sum_{i>=1} c_i(k) v(k - i)``, then
``u_ff(k) = A(q^-1)[v](k)``: its "denominator" is the theta-dependent numerator, frozen at k, and with
every c_i = theta b_i it is P^-1[r / theta], the single-gain ``"pre"`` order of
:mod:`toolbox.parts.feedforward`.  (The recursion ``c_0(k) u(k) = A r(k + d) - sum c_i(k) u(k - i)``, the
inverse of an input-side model, is off by the variation of theta times A applied to y, which for the
integrating plant is 100 times the signal: measured on Fig. 5(b), mvpm with W = 10, RMS e 1.9e-2
against 2.95e-4 for the output-side form.)  theta_m = Q[theta_hat] componentwise (Q of (22), at rest
at 1).  The DOB's ``z^-d Pv^-1[y]`` is the same recursion on y_meas; u_d = Q_d[u(k - d) - z^-d Pv^-1[y]]
as in :mod:`toolbox.parts.dob`.  Q may overshoot and carry theta_m out of the feasible set: theta_m is
projected back onto it (:class:`MVPMThetaModel`; ``projected_fraction`` counts the samples), and
the run reports the largest model-zero radius of theta_hat and theta_m.
"""

from __future__ import annotations

from ...core.metrics import AT_BOUND_TOL
from .blocks import MVPMDisturbanceObserver, MVPMEstimator, MVPMFeedforward, MVPMIdentification, MVPMThetaModel
from .diagnostics import MVPM_METRIC_KEYS, mvpm_metrics, run_metrics
from .model import MultiParameterModel, basis_matrix, model_of, true_parameters, zero_radius_of
from .qp import active_set_solve, osqp_reference, qp_matrices
from .settings import BASES, FEAS_TOL, MAX_ACTIVE_SETS, MAX_PARAMETERS, MVPMSettings

__all__ = ["model_of", "MVPM_METRIC_KEYS", "mvpm_metrics", "run_metrics", "MVPMSettings", "MultiParameterModel",
           "MAX_PARAMETERS",
           "MVPMIdentification", "MVPMEstimator", "MVPMThetaModel", "MVPMFeedforward", "MVPMDisturbanceObserver",
           "qp_matrices", "osqp_reference", "active_set_solve", "zero_radius_of", "true_parameters", "AT_BOUND_TOL",
           "BASES", "basis_matrix", "FEAS_TOL", "MAX_ACTIVE_SETS"]
