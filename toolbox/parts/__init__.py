"""The parts of the paper's Figs. 1-3, one module per concept, each registering its kinds:

* :mod:`~toolbox.parts.plant` and :mod:`~toolbox.parts.nonlinear`: the variable-gain plant P1(z, theta), the
  plant switch, disturbance (43); nonlinear plants integrated by RK4 (the EMPS drive);
* :mod:`~toolbox.parts.feedforward` and :mod:`~toolbox.parts.basis`: F(z) (exact and preview inverses, ZPETC,
  ZMETC, NPZ-ignore, the optimal FIR), F(z, theta) = F(z) / theta of eq. (21), basis-function feedforward;
* :mod:`~toolbox.parts.vpm` and :mod:`~toolbox.parts.estimators`: Pv = theta P(z) (13) and the theta
  estimators (Algorithm 1, the bounded closed form, the exact QP, RLS);
* :mod:`~toolbox.parts.dob`: the disturbance observer of Fig. 3, eqs. (26)-(27);
* :mod:`~toolbox.parts.ilc`: the ILC laws and their settings;
* :mod:`~toolbox.parts.mvpm`: the multi-parameter VPM;
* :mod:`~toolbox.parts.table_feedforward`: a feedforward from a file (a learned one replayed).

They import :mod:`toolbox.core` only.
"""

from . import (  # noqa: F401  (each registers its tables: toolbox.core.sections)
    basis,
    controllers,
    estimators,
    feedforward,
    ilc,
    method,
    mvpm,
    nonlinear,
    plant,
    table_feedforward,
)
