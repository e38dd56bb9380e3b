"""The registries: every feedforward kind, theta estimator and plant kind, declared once.

The rest of the toolbox never compares a kind's name with a string: it looks the kind up here and
asks it what it is (cvxpy's solver table and scipy's ``minimize(method=...)`` are the models: one
entry per kind, and the code that uses it asks the entry's attributes).

``FeedforwardKind``
    What ``FF`` in a method name ``FF[:INVERSE][+dob]`` means: how its blocks are built
    (:mod:`toolbox.assembly.assemble` calls ``build``), whether it takes an approximate inverse, whether it
    needs an estimator, the model gain theta_m it uses at a frozen plant gain theta (for the
    frequency-domain analysis and the stability checks), whether it reads the true theta (then no
    controller can run it: codegen refuses), and whether its theta_m is an estimate (then the
    stability check also freezes mismatched pairs).
``EstimatorKind``
    A theta estimator: its settings class (the ``[estimator.NAME]`` table), its state, its step
    written once on the back-end operations of :class:`toolbox.parts.estimators.Ops` (so it runs both as
    numpy code and inside the rolled CasADi loop), which settings are symbolic parameters of the
    loop, and its per-sample diagnostics.
``PlantKind``
    How the plant block of Fig. 1 is built from a scenario (``[plant] kind``).

Users add kinds from their own module with :func:`register_feedforward`, :func:`register_estimator`
and :func:`register_plant`, and load it with ``--plugin MODULE`` on the command line, the
``VPMFF_PLUGINS`` environment variable (comma-separated modules) or an entry point of the group
:data:`ENTRY_POINT_GROUP` in their package's metadata; :func:`load_plugins` imports them, and sweep
workers (process pools and Dask) load the same list before they run.  A plugin's blocks follow the
protocol of :mod:`toolbox.core.blocks` (CasADi-symbolic), so the compiled loop and codegen work for them.

Every kind declares the names of the metrics its blocks report (``metrics``): a sweep's table has a column
per declared name (the union over its methods), so its header follows the methods, plugins included; a kind
that declares none reports none beyond the tracking metrics (and an estimator's, the identification metrics).
"""

from __future__ import annotations

import functools
import importlib
import os
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import MethodError, ScenarioKeyError
from .metrics import THETA_METRIC_KEYS
from .sections import register_section, section, settings_section, unregister_section

__all__ = ["ENTRY_POINT_GROUP", "FeedforwardKind", "EstimatorKind", "PlantKind", "register_feedforward",
           "register_estimator", "register_plant", "feedforward_kind", "estimator_kind", "plant_kind",
           "feedforward_names", "estimator_names", "plant_names", "load_plugins", "loaded_plugins",
           "unregister", "ControllerKind", "register_controller", "controller_kind", "controller_names"]

#: The entry-point group a package declares its plugin module under (``[project.entry-points."vpmff.plugins"]``).
ENTRY_POINT_GROUP = "vpmff.plugins"
#: Model gains a feedforward kind can use at a frozen plant gain theta (FeedforwardKind.model_gain).
MODEL_GAINS = ("one", "theta")


@dataclass(frozen=True)
class FeedforwardKind:
    """One feedforward kind (module docstring).

    Parameters
    ----------
    name : str
        The ``FF`` of method names (lower case letters and underscores).
    build : callable
        ``build(ctx) -> toolbox.assembly.assemble.Parts``: the feedforward block, the blocks that give theta_m,
        the DOB blocks and the extra recorded signals (:class:`toolbox.assembly.assemble.Context`).
    summary : str
        One line for ``python -m toolbox list`` and the docs.
    takes_inverse : bool
        Accepts ``FF:INVERSE`` (exact | zpetc | ...); False: the name alone.
    inverses : tuple of str or None
        The inverses it accepts (None: every one of :data:`toolbox.parts.feedforward.INVERSES`);
        ``inverse_hint`` says why, in the error for another.
    needs_estimator : bool
        Runs only with a theta estimator (``[method] estimator`` or ``--estimator``).
    observes : bool
        With an estimator given, QS and the estimator run beside the loop (an observer only, unless
        ``needs_estimator``); False: the kind identifies its own parameters (mvpm).
    model_gain : {"one", "theta"}
        theta_m at a frozen plant gain theta: 1 (a fixed model) or theta (the matched model).
    estimated_gain : bool
        theta_m is an estimate, which may sit anywhere in the bounds: the stability check also
        freezes mismatched (theta, theta_m) pairs.
    reads_true_theta : bool
        A reference that reads the true theta; no controller has it (codegen refuses it).
    check_scenario : callable or None
        ``check_scenario(scenario)``: validation at construction of a scenario whose own method is this
        kind (mvpm builds its model, so bad ``[mvpm]`` settings fail when the file is read).
    metrics : tuple of str
        The names of the metrics its blocks report into ``Result.metrics`` (``Block.metrics``) besides the
        tracking metrics every run has (:data:`toolbox.core.metrics.METRIC_KEYS`) and the estimator's
        (:attr:`EstimatorKind.metrics`).  A sweep's table has a column for each declared name, so a name a
        run reports undeclared makes that run a failed row.  Default: none.
    settings : type or None
        The kind's settings: a frozen dataclass (fields documented with :func:`toolbox.core.sections.key`) read
        from its own table ``[table]`` of a scenario (default: ``[feedforward]``); ``scenario.settings(table)``
        (or ``getattr(scenario, table)``) gives the instance.  Registering the kind registers the table.
    table : str or None
        The table's name (default ``"feedforward"`` when ``settings`` is given).
    """

    name: str
    build: Callable[[Any], Any] = field(repr=False)
    summary: str = ""
    takes_inverse: bool = True
    inverses: tuple[str, ...] | None = None
    inverse_hint: str = ""
    needs_estimator: bool = False
    observes: bool = True
    model_gain: str = "one"
    estimated_gain: bool = False
    reads_true_theta: bool = False
    check_scenario: Callable[[Any], None] | None = field(default=None, repr=False)
    metrics: tuple[str, ...] = ()
    settings: type | None = None
    table: str | None = None

    def __post_init__(self) -> None:
        _check_name(self.name, "feedforward")
        if self.settings is not None and self.table is None:
            object.__setattr__(self, "table", "feedforward")   # frozen: the one default, at construction
        _check_metrics(self, "feedforward")
        if self.model_gain not in MODEL_GAINS:
            raise ValueError(f"feedforward {self.name!r}: model_gain = {self.model_gain!r}; expected one of "
                             f"{', '.join(MODEL_GAINS)}")

    def theta_m(self, theta: float) -> float:
        """The model gain at a frozen plant gain ``theta`` (matched or fixed)."""
        return float(theta) if self.model_gain == "theta" else 1.0


@dataclass(frozen=True)
class EstimatorKind:
    """One theta estimator (module docstring).

    Parameters
    ----------
    name : str
        ``[method] estimator = NAME``, ``--estimator NAME``; also the name of its settings table
        ``[estimator.NAME]``.
    step : callable
        ``step(ops, settings, y, phi, theta_prev, lo, hi, guard, state, candidates) -> (theta, state',
        diagnostics)`` on :class:`toolbox.parts.estimators.Ops`; ``settings`` is an instance of
        ``settings_class`` (its ``continuous`` fields may be CasADi symbols), ``state`` a dict by
        ``state_layout``, ``candidates`` the tested values of the sample (for ``candidates``).
        ``diagnostics`` must hold ``steps`` (evaluations of the cost; 0 where the estimate is held).
    settings_class : type or None
        A frozen dataclass of the kind's settings (defaults for every field), or None.
    state_layout : callable
        ``state_layout(settings) -> ((name, size, initial value), ...)``: the estimator's memory
        besides theta(k-1).
    continuous : tuple of str
        Fields of the settings that enter the sample Function as parameters (a sweep over them
        reuses one compiled loop; the others shape the graph).
    candidates : callable or None
        ``candidates(settings, N) -> array (m, N)`` of fractions in [0, 1] of the bounds, tested at
        each sample (exogenous signals of the loop); None: none.
    diagnostics : tuple of str
        Diagnostics besides ``steps`` that runs record, as ``estimator_NAME``.
    structural : tuple of str or None
        The settings that shape the symbolic graph (the loop is cached by them); None: every field
        not in ``continuous``.  Settings that only change exogenous values (a seed) need not be here.
    summary : str
        One line for the docs and ``python -m toolbox list``.
    metrics : tuple of str
        The metrics of a run that estimates theta with it: the estimator block's identification metrics
        (:func:`toolbox.core.metrics.theta_metrics`, the same for every kind: the default).  A sweep's table has a
        column for each (see :attr:`FeedforwardKind.metrics`).
    """

    name: str
    step: Callable[..., Any] = field(repr=False)
    settings_class: type | None = None
    state_layout: Callable[[Any], tuple] = field(default=lambda settings: (), repr=False)
    continuous: tuple[str, ...] = ()
    candidates: Callable[[Any, int], Any] | None = field(default=None, repr=False)
    diagnostics: tuple[str, ...] = ()
    structural: tuple[str, ...] | None = None
    summary: str = ""
    metrics: tuple[str, ...] = THETA_METRIC_KEYS
    #: The ``[method] identification`` modes it runs (toolbox.parts.estimators.IDENTIFICATIONS); by default the
    #: paper's level regression (10) only.  ``"bias"`` also needs ``bias_fit``.
    identifications: tuple[str, ...] = ("level",)
    #: How it fits y = theta phi + c . z under ``identification = "bias"`` (a toolbox.parts.estimators.BiasFit).
    bias_fit: Any = field(default=None, repr=False)
    #: ``continuous`` settings the cost of a run is smooth in, which design by optimisation tunes (toolbox.design).
    designable: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _check_name(self.name, "estimator")
        _check_metrics(self, "estimator")
        if self.settings_class is not None:
            names = set(getattr(self.settings_class, "__dataclass_fields__", {}))
            unknown = [c for c in self.continuous if c not in names]
            if unknown:
                raise ValueError(f"estimator {self.name!r}: continuous setting {unknown[0]!r} is not a field of "
                                 f"{self.settings_class.__name__}")

    def default_settings(self) -> Any:
        return self.settings_class() if self.settings_class is not None else None

    def structure(self, settings: Any) -> tuple:
        """The values of the graph-shaping settings (part of the loop's cache key)."""
        if settings is None:
            return ()
        names = self.structural if self.structural is not None else tuple(
            f for f in settings.__dataclass_fields__ if f not in self.continuous)
        return tuple((f, getattr(settings, f)) for f in names)


@dataclass(frozen=True)
class PlantKind:
    """One plant kind (``[plant] kind``): ``build(scenario) -> Block`` providing ``y``, ``y_meas``, ``d`` and
    ``theta_true`` from ``u``; ``check(params, where)`` validates ``[plant.params]`` at construction;
    ``metrics`` names the metrics its block reports (``Block.metrics``; default none, as
    :attr:`FeedforwardKind.metrics`).  ``prepare(params, where) -> params`` normalises the parameters before
    the check (a Python function given as the ODE becomes its import path); ``linear_part(params)`` gives the
    ``[plant]`` model table where the file states none (or None: then the file must); ``params_doc()`` the
    documented keys of ``[plant.params]`` (:class:`toolbox.core.sections.KeyRow`) for the schema;
    ``code_keys`` the keys of ``[plant.params]`` whose values name code (``"package.module:function"``), which
    only a trusted module may back (:mod:`toolbox.core.trust`)."""

    name: str
    build: Callable[[Any], Any] = field(repr=False)
    check: Callable[[Mapping[str, Any], str], None] = field(default=lambda params, where: None, repr=False)
    summary: str = ""
    metrics: tuple[str, ...] = ()
    prepare: Callable[[dict, str], dict] | None = field(default=None, repr=False)
    linear_part: Callable[[Mapping[str, Any]], Mapping[str, Any] | None] | None = field(default=None, repr=False)
    params_doc: Callable[[], list] | None = field(default=None, repr=False)
    code_keys: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _check_name(self.name, "plant kind")
        _check_metrics(self, "plant kind")


def _check_name(name: Any, what: str) -> None:
    if not isinstance(name, str) or not name or not all(c.islower() or c.isdigit() or c == "_" for c in name) \
            or not name[0].isalpha():
        raise ValueError(f"{what} name {name!r}: expected lower-case letters, digits and underscores, starting "
                         "with a letter")


#: Column names of a sweep's table that no metric may take (toolbox.run.sweep).
RESERVED_METRIC_NAMES = ("point", "method", "status", "error")


def _check_metrics(kind: Any, what: str) -> None:
    """``kind.metrics``: a tuple (a list is taken as one) of distinct metric names, each a column of a sweep's
    table: lower-case letters, digits and underscores, none of :data:`RESERVED_METRIC_NAMES`."""
    names = kind.metrics
    if isinstance(names, str) or not isinstance(names, (tuple, list)):
        raise ValueError(f"{what} {kind.name!r}: metrics = {names!r}; expected a tuple of metric names")
    for m in names:
        if not isinstance(m, str) or not m or not all(c.islower() or c.isdigit() or c == "_" for c in m):
            raise ValueError(f"{what} {kind.name!r}: metric name {m!r}; expected lower-case letters, digits and "
                             "underscores")
        if m in RESERVED_METRIC_NAMES:
            raise ValueError(f"{what} {kind.name!r}: metric name {m!r} is a column every sweep row has; expected "
                             f"another name (reserved: {', '.join(RESERVED_METRIC_NAMES)})")
    if len(set(names)) != len(names):
        raise ValueError(f"{what} {kind.name!r}: metrics = {tuple(names)!r} names one metric twice")
    object.__setattr__(kind, "metrics", tuple(names))   # frozen: the one normalisation, at construction


_FEEDFORWARDS: dict[str, FeedforwardKind] = {}
_ESTIMATORS: dict[str, EstimatorKind] = {}
_PLANTS: dict[str, PlantKind] = {}
_TABLES = {FeedforwardKind: _FEEDFORWARDS, EstimatorKind: _ESTIMATORS, PlantKind: _PLANTS}
#: The feedforward name of the ILC methods (``ilc:LAW``), which the grammar of method names keeps for itself.
ILC_FEEDFORWARD = "ilc"
#: Names the grammar of method names keeps for itself (toolbox.assembly.methods).
RESERVED = (ILC_FEEDFORWARD, "dob")


def _register(kind, replace: bool):
    table = _TABLES[type(kind)]
    if kind.name in RESERVED and type(kind) is FeedforwardKind:
        raise ValueError(f"feedforward name {kind.name!r} is reserved by the method grammar")
    if kind.name in table and not replace and table[kind.name] is not kind:
        raise ValueError(f"{type(kind).__name__} {kind.name!r} is already registered (pass replace=True)")
    table[kind.name] = kind
    return kind


def register_feedforward(kind: FeedforwardKind, replace: bool = False) -> FeedforwardKind:
    """Add a feedforward kind (a plugin's, or a built-in one); the same object twice is a no-op.  A kind with
    ``settings`` registers its table too (:func:`toolbox.core.sections.settings_section`)."""
    if not isinstance(kind, FeedforwardKind):
        raise TypeError(f"register_feedforward: expected a FeedforwardKind, got {kind!r}")
    if kind.settings is not None:
        owner = next((k for k in _FEEDFORWARDS.values() if k.table == kind.table and k.name != kind.name), None)
        if owner is not None and owner.settings is not kind.settings:
            raise ValueError(f"feedforward {kind.name!r}: table [{kind.table}] holds the settings of {owner.name!r}; "
                             "expected a table of its own (FeedforwardKind(table=...))")
    _register(kind, replace)
    if kind.settings is not None and section(kind.table) is None:
        register_section(settings_section(kind.table, kind.settings, f"settings of the feedforward {kind.name!r}"))
    return kind


def register_estimator(kind: EstimatorKind, replace: bool = False) -> EstimatorKind:
    """Add a theta estimator."""
    if not isinstance(kind, EstimatorKind):
        raise TypeError(f"register_estimator: expected an EstimatorKind, got {kind!r}")
    return _register(kind, replace)


def register_plant(kind: PlantKind, replace: bool = False) -> PlantKind:
    """Add a plant kind."""
    if not isinstance(kind, PlantKind):
        raise TypeError(f"register_plant: expected a PlantKind, got {kind!r}")
    return _register(kind, replace)


def unregister(kind: FeedforwardKind | EstimatorKind | PlantKind | ControllerKind) -> None:
    """Remove a kind (tests and interactive sessions), and the table it registered."""
    table = _TABLES[type(kind)]
    if table.get(kind.name) is kind:
        del table[kind.name]
    if isinstance(kind, FeedforwardKind) and kind.settings is not None and section(kind.table) is not None:
        if not any(k.table == kind.table for k in _FEEDFORWARDS.values()):
            unregister_section(section(kind.table))


def feedforward_names() -> tuple[str, ...]:
    return tuple(_FEEDFORWARDS)


def estimator_names() -> tuple[str, ...]:
    return tuple(_ESTIMATORS)


def plant_names() -> tuple[str, ...]:
    return tuple(_PLANTS)


def feedforward_kind(name: str, where: str = "method") -> FeedforwardKind:
    if name not in _FEEDFORWARDS:
        raise MethodError(f"{where}: unknown feedforward {name!r}; expected one of {', '.join(_FEEDFORWARDS)} "
                          "(or a plugin's: --plugin MODULE)")
    return _FEEDFORWARDS[name]


def estimator_kind(name: str, where: str = "estimator") -> EstimatorKind:
    if name not in _ESTIMATORS:
        raise ScenarioKeyError(f"{where} {name!r}: expected one of {', '.join(_ESTIMATORS)} "
                               "(or a plugin's: --plugin MODULE)")
    return _ESTIMATORS[name]


def plant_kind(name: str, where: str = "plant.kind") -> PlantKind:
    if name not in _PLANTS:
        raise ScenarioKeyError(f"{where} = {name!r}: expected one of {', '.join(_PLANTS)} "
                               "(or a plugin's: --plugin MODULE)")
    return _PLANTS[name]


_LOADED: list[str] = []


def loaded_plugins() -> tuple[str, ...]:
    """The plugin modules loaded in this process, in order (sweep workers load the same)."""
    return tuple(_LOADED)


@functools.lru_cache(maxsize=4)
def _entry_point_modules(path: tuple[str, ...]) -> list[str]:
    """The modules of :data:`ENTRY_POINT_GROUP`'s entry points, looked up once per ``sys.path`` (a scan of every
    installed distribution's metadata: 6 ms, which a sweep's worker paid at every task)."""
    from importlib.metadata import entry_points as _eps

    return [ep.value.split(":")[0] for ep in _eps(group=ENTRY_POINT_GROUP)]


def load_plugins(modules: Iterable[str] = (), entry_points: bool = True, environment: bool = True
                 ) -> tuple[str, ...]:
    """Import plugin modules (each registers its kinds when imported); returns every module loaded so far.

    ``modules``: dotted module names (``--plugin``); ``environment``: also those of ``VPMFF_PLUGINS``
    (comma-separated); ``entry_points``: also every entry point of :data:`ENTRY_POINT_GROUP`.  A
    module is imported once per process.

    Raises
    ------
    ImportError
        A module that cannot be imported, named with what was expected.
    """
    names = list(modules)
    if environment:
        names += [m.strip() for m in os.environ.get("VPMFF_PLUGINS", "").split(",") if m.strip()]
    if entry_points:
        names += _entry_point_modules(tuple(sys.path))
    for name in names:
        if name in _LOADED:
            continue
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ImportError(f"plugin {name!r} could not be imported ({exc}); expected an importable module that "
                              "registers its kinds with toolbox.core.registry") from exc
        _LOADED.append(name)
    return tuple(_LOADED)


# ---------------------------------------------------------------------------- controller kinds
@dataclass(frozen=True)
class ControllerKind:
    """One controller kind (``[controller] kind``): its settings class, the ``[controller]`` table's keys.

    ``settings`` is a frozen dataclass with ``from_table(table, where, Ts)`` and ``to_table()`` (the table
    with its ``kind``) whose instance is ``scenario.controller``; it provides the controller's LTI pair
    ``two_dof(Ts) -> (C_e, C_y or None)`` of u_fb = C_e[e_meas] - C_y[y_meas], which the loop, the analysis,
    the ILC's T, the DOB and codegen read.  The loop's controller blocks are LTI blocks of that pair unless
    ``build(scenario) -> blocks`` gives them (reading ``e_meas`` and ``y_meas``, providing ``u_fb``; the PD's
    block declares its gains as design parameters).  A kind without an LTI pair (``lti = False``) must build its
    blocks, and the features that need the pair refuse it by name.  ``design_names`` names the design parameters
    its blocks declare (``Block.designables``), with what each is, for design specs and the docs."""

    name: str
    settings: type = field(repr=False)
    summary: str = ""
    lti: bool = True
    build: Callable[[Any], tuple] | None = field(default=None, repr=False)
    design_names: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_name(self.name, "controller kind")
        for attr in ("from_table", "to_table"):
            if not hasattr(self.settings, attr):
                raise ValueError(f"controller kind {self.name!r}: settings {self.settings!r} has no {attr}")
        if not self.lti and self.build is None:
            raise ValueError(f"controller kind {self.name!r}: a kind without an LTI pair needs build(scenario)")


_CONTROLLERS: dict[str, ControllerKind] = {}
_TABLES[ControllerKind] = _CONTROLLERS


def register_controller(kind: ControllerKind, replace: bool = False) -> ControllerKind:
    """Add a controller kind."""
    if not isinstance(kind, ControllerKind):
        raise TypeError(f"register_controller: expected a ControllerKind, got {kind!r}")
    return _register(kind, replace)


def controller_names() -> tuple[str, ...]:
    return tuple(_CONTROLLERS)


def controller_kind(name: str, where: str = "controller.kind") -> ControllerKind:
    if not isinstance(name, str) or name not in _CONTROLLERS:
        raise ScenarioKeyError(f"{where} = {name!r}: expected one of {', '.join(_CONTROLLERS)} "
                               "(or a plugin's: --plugin MODULE)")
    return _CONTROLLERS[name]
