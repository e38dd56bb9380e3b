"""Batch sweeps: a base scenario, axes over any scenario key, a list of methods; run on local processes or
a Dask cluster, streamed to one tidy, resumable table.

A sweep spec (TOML)::

    base = "fig5b"                         # a built-in name or a scenario .toml (relative to the spec)
    methods = ["fixed", "fixed+dob", "vpm+dob"]
    estimator = "seek"                     # optional: for the methods that estimate theta
    [axes]
    "plant.theta.amplitude" = [0.0, 0.1, 0.2, 0.3]                              # a grid
    "plant.theta.omega" = { random = "loguniform", low = 0.1, high = 10.0, n = 25, seed = 1 }

The runs are the Cartesian product of the axes (a random axis contributes its n seeded samples): point i is
the i-th combination, the last axis fastest (:class:`SweepPoints` makes it from the axes when asked).  A sweep
has at most :data:`MAX_RUNS` runs (points x methods), checked from the axes' lengths and each random axis's
``n`` before any value is made.  An axis is a dotted scenario key, or one of the *derived* axes of
:data:`DERIVED` (declared here, never guessed): ``bounds_width = w`` sets ``method.bounds = [1 - w/2, 1 + w/2]``.

Checked before the first run, so that a bad spec fails at once: the methods (parsed; none twice, none that
learns over trials), the estimator (registered), the axis keys (two axes may not set one key), and each axis
value once against the base scenario (a grid axis every value, a random axis its smallest and largest sample:
a value's range checks are monotone in it).  A value the base scenario refuses is a spec error naming the axis
and the value.  What depends on a combination of values (the models and the loop's stability: a
:class:`~toolbox.errors.ModelError` such as ``UnstableModelError``) is checked with each point instead: a point
that fails it is a failed row, and the sweep goes on.  Methods that do not estimate theta run without the
scenario's estimator (as in the paper study), so their rows carry no identification metrics.

Output, in ``--out DIR``: ``sweep.json`` (the spec, its hash, the axes, versions) and ``results.csv``, one
row per run and method: ``point``, ``method``, the axis values, the metrics the methods declare (the union of
their kinds' ``metrics``: :func:`toolbox.assembly.assemble.declared_metrics`), ``status``, ``error`` and
``warnings`` (the run's warning codes, :mod:`toolbox.run.diagnostics`, from the metrics the batch has).  Rows are
appended and flushed as runs finish.  ``results.csv`` is never truncated in place: it is created, and repaired
by ``--resume``, as a new file that is fsynced and renamed over the old one (the folder fsynced too), so a
kill at any instant leaves every finished row.  ``--resume`` keeps a file only if its header is this
sweep's (else it refuses, naming the difference), checks every row (the point one of the grid, the method one
of the sweep's, the axis cells the point's, each metric a number or empty, the status ok or failed) and runs
again what is missing, failed or bad, with a warning naming each bad line and why.
"""

from __future__ import annotations

# ``X as X``: the other public names of the module this package was (before issue 27), still reachable here; their
# home is the submodule (a monkeypatch of a setting such as CHUNK_BYTES goes there: toolbox.run.sweep.results)
from ...core.axes import DERIVED
from .plot import plot_sweep
from .results import CHUNK_BYTES as CHUNK_BYTES
from .results import MAX_ROW_WARNINGS as MAX_ROW_WARNINGS
from .results import RESULTS_FILE as RESULTS_FILE
from .results import read_results, read_sweep
from .running import FSYNC_SECONDS as FSYNC_SECONDS
from .running import MAX_RETRIES as MAX_RETRIES
from .running import POINTS_PER_TASK as POINTS_PER_TASK
from .running import run_point as run_point
from .running import run_points as run_points
from .running import run_sweep
from .spec import BUILTIN_SWEEPS, MAX_RUNS, Sweep, SweepPoints, load_sweep
from .spec import RANDOM_KINDS as RANDOM_KINDS
from .spec import STATUS_COLUMNS as STATUS_COLUMNS
from .spec import STATUSES as STATUSES

__all__ = ["DERIVED", "MAX_RUNS", "Sweep", "SweepPoints", "load_sweep", "run_sweep", "read_results", "read_sweep",
           "plot_sweep", "BUILTIN_SWEEPS"]
