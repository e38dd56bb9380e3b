"""Scenarios: a run described as data, frozen and validated, loaded from TOML or built in Python.

The schema (a public contract: keys may be added, these keep working)::

    name = "fig5b"                   # optional in a file (defaults to the file's stem)
    description = "..."              # optional, shown by `python -m toolbox list`
    Ts = 0.004                       # sampling period [s], > 0
    duration = 40.0                  # [s]; duration / Ts must be an integer N (to 1e-9)
    [plant]                          # P(z), descending powers of z ...
    num = [0.7979e-5, 0.7957e-5]
    den = [1.0, -1.992, 0.992]
    # ... or continuous = {num = [1.0], den = [1.0, 2.0, 0.0]} with discretize = "zoh"
    theta_acts_on = "output"         # or "input" (toolbox.parts.plant)
    allow_unstable = false           # an unstable P is refused unless true
    [plant.theta]                    # constant | line | sine | step | table (toolbox.core.signals); default constant 1
    [plant.switch]                   # optional: P -> P' at `at` seconds (num/den or continuous);
                                     #   form = "difference_equation" | "output_map" (toolbox.parts.plant)
    kind = "variable_gain"           # or "ode": a nonlinear plant integrated by RK4 (toolbox.parts.nonlinear), whose
                                     #   [plant.params] are the axis library (mass, gain, viscous, coulomb,
                                     #   friction = "sign" | "tanh", velocity_scale, stribeck, stribeck_velocity,
                                     #   offset, saturation, quantization, substeps, theta_parameter = "mass" |
                                     #   "gain") or ode = "package.module:function" with states, parameters,
                                     #   output, theta_parameter, theta_scaling; the num/den above are then its
                                     #   linear part (for the axis library derived if left out)
    [model]                          # optional: the model the feedforward inverts (default: the nominal P)
    [disturbance]                    # optional; none | constant | sine | output_cosine | table
    [reference]                      # sine | multisine | scurve | table
    [controller]                     # pd (kp, kd; eq. (37)) | tf (num, den) | cascade (kp [1/s], kv: u = kv (kp
                                     #   (r - y) - v_hat)) | two_dof (e = {num, den}, y = {num, den}: u = C_e[e]
                                     #   - C_y[y]); with C_y a feedforward adds C_y[r] (toolbox.assembly.assemble)
    [method]                         # feedforward = none | fixed | vpm | mvpm | oracle | oracle_raw | invdyn | bf
                                     #   (default fixed; invdyn: the ode axis's inverse dynamics,
                                     #   toolbox.parts.nonlinear;
                                     #   bf: basis functions of the reference, toolbox.parts.basis)
                                     # inverse = "exact" | "zpetc" | "zmetc" | "npz_ignore" | "fir"; zero_radius
                                     #   (zeros with |z| < radius are cancelable, default 1.0)
                                     # fir = {taps, preview, w_max, w_min, grid, n_freq, u_max} (the
                                     #   optimal FIR inverse, toolbox.parts.feedforward.FIRSettings)
                                     # dob = true | false (Fig. 3's DOB)
                                     # q_filter, q_d_filter = {num, den} | {kind = "butterworth", order,
                                     #   cutoff_hz} (default eq. (44)); q_on = "theta" | "u_ff"
                                     # inverse_order = "pre" | "post"; oracle_preview = 0 (samples)
                                     # estimator = "seek" | "closed_form" | "qp" | "rls" (optional)
                                     # bounds = [lo, hi] (required with an estimator; 0 < lo < hi)
                                     # qs_input = "u" | "u_minus_ud" | "parallel_loop" (toolbox.parts.vpm)
                                     # identification = "level" | "differenced" | "bias": what theta is fitted
                                     #   to (toolbox.parts.vpm.EstimatorBlock); bias_terms = ["output", "force",
                                     #   "coulomb"] (bias: recursive least squares, estimator = "rls")
    [estimator]                      # optional: guard, and [estimator.seek] / .qp / .rls settings
                                     # (toolbox.parts.estimators; defaults documented there)
    [actuator]                       # optional: limit, rate_limit (> 0): saturation with DOB anti-windup
    [ilc]                            # optional: law, trials, gamma, lead, q_filter, ... (toolbox.parts.ilc); for the
                                     #   law bf: weight_e, weight_dtheta, max_condition
    [mvpm]                           # optional: basis = "delta" | "z", parameters = ["beta0", "beta1"],
                                     #   bounds = [[lo, hi], ...], window, rho, shape_rho, zero_radius
                                     #   (the multi-parameter VPM, toolbox.parts.mvpm.MVPMSettings)
    [noise]                          # optional: sigma >= 0, seed (int, default 0): measurement noise on y
    [bf]                             # optional: terms = ["acc", "vel", ...], theta = [...] (else fitted to the
                                     #   model's inverse): the basis-function feedforward (toolbox.parts.basis);
                                     #   adapt = "none" | "rls", forgetting in (0, 1], p0 > 0 (online RLS)

Table files (``file = "theta.csv"``) are one numeric column with an optional header
line, with a path relative to the TOML file.  In Python, wherever a model table is
expected a ``control.TransferFunction`` may be given instead (its dt must equal Ts;
``Ts`` may then be omitted and is taken from the plant).

Each table is declared by the part that owns it (:mod:`toolbox.core.sections`: ``python -m toolbox schema``
prints them all, with every key's type, default and doc), and a :class:`Scenario` is data: building one reads
and checks the tables, their files and the sample grid.  What depends on the models (stability, the method
grammar, the multi-parameter model) is checked by :func:`toolbox.assembly.validate.validate`, which
:func:`toolbox.load_scenario`, ``simulate``, the CLI and the sweeps call.
"""

from __future__ import annotations

import functools
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import control
import numpy as np

from . import parts  # noqa: F401  (every built-in table is declared by its part: toolbox.core.sections)
from .core import memory
from .core.registry import plant_kind
from .core.schema import check_number, check_string, check_table
from .core.sections import TOP_LEVEL, ReadContext, WriteContext, sections
from .core.signals import disturbance_signal, theta_signal
from .core.systems import LTI_TYPES, check_dt, is_continuous
from .core.trust import check_path, fragment
from .errors import (
    SamplingTimeError,
    ScenarioError,
    ScenarioFileNotFoundError,
    ScenarioKeyError,
    ScenarioTypeError,
)

__all__ = ["GRID_TOL", "MAX_SAMPLES", "MAX_TOML_BYTES", "Scenario", "check_theta", "read_scenario", "set_dotted",
           "read_toml", "register_builtin_scenarios", "builtin_scenario_names"]

#: duration / Ts must be within GRID_TOL of an integer.
GRID_TOL = 1e-9
#: At most this many samples a run (N = duration / Ts), refused at construction before any signal is allocated:
#: it admits the 10^7-sample streamed run and keeps a typo (duration = 1e300) from asking for the machine's memory.
MAX_SAMPLES = 10 ** 8


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def set_dotted(table: dict, keys: Sequence[str], value: Any, where: str) -> None:
    """Set ``table[keys[0]][keys[1]][...] = value``, making the tables on the way (what :meth:`Scenario.with_values`
    and a batch's signal tables do with a dotted key); ``where`` is the key as written, for the error.

    Raises
    ------
    ScenarioKeyError
        A part on the way is a value, not a table."""
    node = table
    for part in keys[:-1]:
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ScenarioKeyError(f"{where}: {part!r} is a value, not a table")
        node = nxt
    node[keys[-1]] = value


def check_theta(theta: np.ndarray, Ts: float) -> None:
    """Refuse a theta(k) that is not positive throughout the run (the scenario's own check, also made where a
    batch sets the theta rule without building a scenario: :mod:`toolbox.run.batch`)."""
    if np.any(theta <= 0):
        k = int(np.flatnonzero(theta <= 0)[0])
        raise ScenarioError(
            f"plant.theta = {theta[k]:.6g} at t = {k * Ts:.6g} s (sample {k}); expected theta > 0 "
            "throughout the run (theta is the plant's gain: at 0 the plant vanishes, below it the loop's sign "
            "flips)")


@dataclass(frozen=True)
class Scenario:
    """An immutable scenario (module docstring for the schema): the grid and one value per registered table.

    Build it with :meth:`from_dict`, :meth:`from_toml` or :func:`toolbox.load_scenario`; derive variants with
    :meth:`with_values`.  A table is an attribute (``scenario.plant``, ``scenario.method``, ``scenario.bf``, a
    plugin feedforward's ``scenario.myff``), as is :meth:`settings` by name.
    """

    name: str
    Ts: float
    duration: float
    tables: tuple[tuple[str, Any], ...] = field(repr=False)
    description: str = ""
    base_dir: Path | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_name", dict(self.tables))
        check_dt(self.Ts, "Ts")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ScenarioTypeError(f"duration = {self.duration!r}: expected a number of seconds > 0")
        ratio = self.duration / self.Ts
        if not ratio <= MAX_SAMPLES + GRID_TOL:
            count = f"{round(ratio)}" if ratio < 2 ** 63 else f"{ratio:.6g}"   # exact where it is an integer
            raise ScenarioError(f"duration = {self.duration!r} at Ts = {self.Ts!r} is {count} samples; expected at "
                                f"most MAX_SAMPLES = {MAX_SAMPLES} a run")
        if abs(ratio - round(ratio)) > GRID_TOL:
            raise ScenarioError(
                f"duration = {self.duration!r} is not a whole number of samples of Ts = {self.Ts!r} "
                f"(duration/Ts = {ratio!r}); expected an integer within {GRID_TOL}"
            )
        w_max = self.method.fir.w_max
        if w_max is not None and w_max > math.pi / self.Ts:
            raise ScenarioTypeError(f"method.fir.w_max = {w_max!r} rad/s: expected at most pi/Ts = "
                                    f"{math.pi / self.Ts:.6g} (the Nyquist frequency)")
        if self.plant.switch is not None and not (0.0 <= self.plant.switch.at < self.duration):
            raise ScenarioError(f"plant.switch.at = {self.plant.switch.at!r}: expected a time in [0, duration = "
                                f"{self.duration!r})")
        # the signals this scenario holds must fit before any is made (a table is then read streamed)
        memory.check(memory.SCENARIO_ARRAYS * 8 * self.N, f"scenario {self.name!r}",
                     f"{memory.SCENARIO_ARRAYS} signals of N = {self.N} samples")
        # tables are read (and their lengths checked) now, not half-way through a batch
        check_theta(self.theta(), self.Ts)
        self.disturbance_exogenous()

    def __getattr__(self, name: str) -> Any:
        tables = self.__dict__.get("_by_name")
        if tables is not None and name in tables:
            return tables[name]
        raise AttributeError(f"Scenario has no attribute or table {name!r}")

    def settings(self, name: str) -> Any:
        """The value of table ``name`` (a plugin feedforward's settings, ``[bf]``, ``[mvpm]``...)."""
        if name not in self._by_name:
            raise ScenarioKeyError(f"scenario: no table {name!r}; tables: {', '.join(self._by_name)}")
        return self._by_name[name]

    # -- derived ---------------------------------------------------------------------
    # The models and signals below are computed once per scenario, when first asked for, and kept on the
    # instance (a frozen dataclass holds data; with_values builds a new scenario, with its own).
    @property
    def N(self) -> int:
        """Number of samples, k = 0..N-1."""
        return int(round(self.duration / self.Ts))

    @functools.cached_property
    def t(self) -> np.ndarray:
        return _readonly(np.arange(self.N) * self.Ts)

    @functools.cached_property
    def plant_tf(self) -> control.TransferFunction:
        return self.plant.model.tf(self.Ts)

    @functools.cached_property
    def switch_tf(self) -> control.TransferFunction | None:
        return None if self.plant.switch is None else self.plant.switch.model.tf(self.Ts)

    @property
    def switch_k(self) -> int | None:
        return None if self.plant.switch is None else int(round(self.plant.switch.at / self.Ts))

    @functools.cached_property
    def model_tf(self) -> control.TransferFunction:
        """The model the feedforward inverts: ``[model]``, or else the nominal plant P."""
        return (self.model or self.plant.model).tf(self.Ts)

    @functools.cached_property
    def controller_tf(self) -> control.TransferFunction:
        """The loop's feedback C as y sees it (C_e + C_y for a 2-DOF controller)."""
        return self.controller.tf(self.Ts)

    @functools.cached_property
    def controller_parts(self) -> tuple[control.TransferFunction, control.TransferFunction | None]:
        """(C_e, C_y) of u_fb = C_e[e_meas] - C_y[y_meas] (C_y None for one degree of freedom)."""
        return self.controller.two_dof(self.Ts)

    @functools.cached_property
    def q_tf(self) -> control.TransferFunction:
        """Q of eq. (22) (default (44))."""
        return self.method.q_filter.tf(self.Ts, "method.q_filter")

    @functools.cached_property
    def q_d_tf(self) -> control.TransferFunction:
        """Q_d of the DOB (default (44))."""
        return self.method.q_d_filter.tf(self.Ts, "method.q_d_filter")

    @functools.cached_property
    def _theta(self) -> np.ndarray:
        return _readonly(theta_signal(self.plant.theta, self.N, self.Ts))

    @functools.cached_property
    def _disturbance(self) -> np.ndarray:
        return _readonly(disturbance_signal(self.disturbance, self.N, self.Ts))

    def theta(self) -> np.ndarray:
        """theta(k), k = 0..N-1 (read once: a table file is read when the scenario is built; read-only)."""
        return self._theta

    def disturbance_exogenous(self) -> np.ndarray:
        """The exogenous part of d(k) (read-only)."""
        return self._disturbance

    @functools.cached_property
    def memo(self) -> dict:
        """Results of pure checks and models of this scenario (the validation step, the analysis's frozen-point
        checks, the multi-parameter model keep theirs here): the scenario is immutable, so they hold for its
        life.  Not data: not in :meth:`to_dict`, equality or the hash of the manifest."""
        return {}

    # -- dict / TOML -------------------------------------------------------------------
    def to_dict(self, file_hashes: bool = False, *, resolve_files: bool | None = None) -> dict[str, Any]:
        """The TOML-shaped dict, each table written by its section.  ``file_hashes``: each table file as its path
        relative to the scenario's folder (as written) with its ``sha256`` (what outputs and the scenario hash
        record: the files' content, not where the checkout lives; reading such a scenario checks the hash).
        ``resolve_files`` is the earlier name of ``file_hashes``."""
        wctx = WriteContext(file_hashes if resolve_files is None else resolve_files)
        d: dict[str, Any] = {"name": self.name}
        if self.description:
            d["description"] = self.description
        d.update({"Ts": self.Ts, "duration": self.duration})
        for sec in sections():
            if sec.name in self._by_name and (table := sec.write(self._by_name[sec.name], wctx)) is not None:
                d[sec.name] = table
        return d

    def to_toml(self, file_hashes: bool = False, *, resolve_files: bool | None = None) -> str:
        """:meth:`to_dict` as TOML."""
        import tomli_w

        return tomli_w.dumps(self.to_dict(file_hashes, resolve_files=resolve_files))

    def imports(self) -> list[tuple[str, str]]:
        """The code this scenario names, as (key, ``"module:function"``) pairs: the values of the plant kind's
        ``code_keys`` (:mod:`toolbox.core.trust` decides whether they may be imported; nothing is imported here)."""
        params = dict(self.plant.params)
        return [(f"plant.params.{k}", params[k]) for k in plant_kind(self.plant.kind).code_keys
                if isinstance(params.get(k), str)]

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        path = Path(path)
        data = read_toml(path, "scenario file")
        data.setdefault("name", path.stem)
        return cls.from_dict(data, base_dir=path.parent.resolve())

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: str | Path | None = None) -> Scenario:
        """Build a scenario from a TOML-shaped mapping: the top-level keys, then each registered table read by
        its section (:mod:`toolbox.core.sections`), in the order files write them."""
        data = check_table(data, "scenario")
        secs = sections()
        check_table(data, "scenario", (*TOP_LEVEL, *(s.name for s in secs)))
        for key in ("duration", *(s.name for s in secs if s.required)):
            if key not in data:
                raise ScenarioKeyError(f"scenario: missing required key {key!r}")
        plant = data["plant"]
        if "Ts" in data:
            Ts = check_number(data["Ts"], "Ts", positive=True)
        elif isinstance(plant, LTI_TYPES) or (isinstance(plant, Mapping) and "tf" in plant):
            model = plant["tf"] if isinstance(plant, Mapping) else plant
            if is_continuous(model):
                raise SamplingTimeError("scenario: missing required key 'Ts': the plant is a continuous-time model "
                                        "(dt = 0), discretised at the scenario's Ts; give Ts (or a discrete plant)")
            Ts = check_dt(getattr(model, "dt", None), "plant")
        else:
            raise ScenarioKeyError("scenario: missing required key 'Ts'")
        ctx = ReadContext(Ts, Path(base_dir).resolve() if base_dir is not None else None)
        tables = tuple((s.name, s.read(data.get(s.name), ctx)) for s in secs)
        return cls(name=check_string(data.get("name", "scenario"), "name"), Ts=Ts,
                   duration=check_number(data["duration"], "duration", positive=True), tables=tables,
                   description=check_string(data.get("description", ""), "description"), base_dir=ctx.base_dir)

    def with_values(self, values: Mapping[str, Any]) -> Scenario:
        """A copy with dotted keys set, e.g. ``{"plant.theta.amplitude": 0.2}``; read again."""
        d = self.to_dict()
        for dotted, val in values.items():
            set_dotted(d, str(dotted).split("."), val, str(dotted))
        return Scenario.from_dict(d, base_dir=self.base_dir)


#: Bytes of a scenario, sweep or design file read at most (the largest shipped is about 2 KB): a data file is
#: settings, not data, and a huge one is refused before it is read.
MAX_TOML_BYTES = 2 ** 20


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """A TOML file as a dict: ScenarioFileNotFoundError if missing, ScenarioError if malformed, not UTF-8 or over
    :data:`MAX_TOML_BYTES` (one reader for scenario, sweep and design files).  A parse error names the file, line
    and column and quotes at most a short, escaped fragment of the line."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioFileNotFoundError(f"{what} {str(path)!r} not found")
    size = path.stat().st_size
    if size > MAX_TOML_BYTES:
        raise ScenarioError(f"{path}: {what} of {size} bytes; expected at most {MAX_TOML_BYTES} (MAX_TOML_BYTES)")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ScenarioError(f"{path}: malformed TOML: bytes that are not UTF-8 at line {line}, column {column} "
                            f"({fragment(raw[exc.start:exc.start + 8])})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        found = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        near = ""
        if found:
            lines = text.splitlines()
            k, col = int(found.group(1)), int(found.group(2))
            if 1 <= k <= len(lines):
                near = f" near {fragment(lines[k - 1][max(0, col - 11):col + 10])}"
        raise ScenarioError(f"{path}: malformed TOML: {msg}{near}") from None


#: Built-in scenarios by name: name -> factory (toolbox.paper registers the paper's cases).
_BUILTIN: dict[str, Any] = {}


def register_builtin_scenarios(names, factory) -> None:
    """Make ``factory(name)`` the built-in scenario ``name`` for each of ``names`` (``load_scenario``,
    the CLI); the paper's cases are registered by :mod:`toolbox.paper`."""
    for name in names:
        _BUILTIN[str(name)] = factory


def builtin_scenario_names() -> tuple[str, ...]:
    return tuple(_BUILTIN)


def read_scenario(spec: str | Path | Scenario, base_dir: str | Path | None = None, where: str = "scenario"
                  ) -> Scenario:
    """A built-in scenario name (see ``python -m toolbox list``), a ``.toml`` path (relative to ``base_dir``
    if given, e.g. the folder of the sweep or design file that names it), or a Scenario: the one place a
    name or a file is resolved.  The scenario is read, not validated: :func:`toolbox.load_scenario` (the CLI,
    sweeps and design specs) reads it here and validates it (:func:`toolbox.assembly.validate.validate`)."""
    if isinstance(spec, Scenario):
        return spec
    if not isinstance(spec, (str, Path)):
        raise ScenarioTypeError(f"{where}: expected a built-in name or a .toml path, got {spec!r}")
    text = str(spec)
    if text in _BUILTIN:
        return _BUILTIN[text](text)
    # named by a data file (a sweep's base, a design spec's scenarios): inside that file's folder (toolbox.core.trust)
    path = check_path(text, Path(base_dir), where) if base_dir is not None else Path(text)
    if path.is_file():
        return Scenario.from_toml(path)
    if path.suffix == ".toml":
        raise ScenarioFileNotFoundError(f"{where}: {text!r} is neither a built-in name ({', '.join(_BUILTIN)}) nor "
                                        f"a file ({path} not found)")
    raise ScenarioKeyError(
        f"{where}: unknown scenario {text!r}; expected a built-in name ({', '.join(_BUILTIN)}) or a .toml file"
    )
