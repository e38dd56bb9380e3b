"""Exceptions of the toolbox.

Every class subclasses the builtin it refines (as python-control's
``control/exception.py`` does), so a caller can catch either the toolbox class
or the builtin.  Messages name the offending model, key or value and say what
was expected; the CLI prints them as one ``error: ...`` line with exit status 2.
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = [
    "ToolboxError",
    "ModelError",
    "ImproperModelError",
    "SamplingTimeError",
    "UnstableModelError",
    "AlgebraicLoopError",
    "ScenarioError",
    "ScenarioKeyError",
    "ScenarioTypeError",
    "TableFileError",
    "ScenarioFileNotFoundError",
    "MethodError",
    "SimulationError",
    "RunTooLargeError",
    "TrustError",
    "UntrustedImportError",
    "UntrustedPathError",
    "CacheError",
    "CacheSettingError",
    "StabilityWarning",
    "IdentificationWarning",
    "RunWarning",
    "BoundWarning",
    "RingingWarning",
    "TrackingLossWarning",
]


class ToolboxError(Exception):
    """Base class of every error the toolbox raises on purpose."""


class ModelError(ToolboxError, ValueError):
    """An LTI model is invalid (not discrete, not SISO, non-finite coefficients, ...)."""


class ImproperModelError(ModelError):
    """A transfer function is improper (non-causal) where a proper one is required."""


class SamplingTimeError(ModelError):
    """A sampling time is not positive, or two models of one loop disagree on it."""


class UnstableModelError(ModelError):
    """A model is unstable where stability is required and not explicitly waived."""


class AlgebraicLoopError(ModelError):
    """The loop would contain an instantaneous (algebraic) feedback path."""


class ScenarioError(ToolboxError, ValueError):
    """A scenario value is invalid."""


class ScenarioKeyError(ScenarioError, KeyError):
    """A scenario key is unknown or a required key is missing."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ScenarioTypeError(ScenarioError, TypeError):
    """A scenario value has the wrong type."""


class TableFileError(ScenarioError):
    """A table file (theta, disturbance, reference) is empty, malformed or of the wrong length."""


class ScenarioFileNotFoundError(ScenarioError, FileNotFoundError):
    """A scenario or table file does not exist."""

    def __str__(self) -> str:  # FileNotFoundError would format (errno, strerror)
        return str(self.args[0]) if self.args else ""


class MethodError(ToolboxError, ValueError):
    """A method name does not follow the grammar or names something not implemented."""


class SimulationError(ToolboxError, RuntimeError):
    """A simulation produced a non-finite signal or could not be run."""


class RunTooLargeError(ToolboxError, MemoryError):
    """A run (or a table, or a sweep) would need more memory than is available or allowed; refused before any of
    it is allocated, with the estimate (:mod:`toolbox.core.memory`)."""


class TrustError(ScenarioError, PermissionError):
    """A data file asked for something the user has not trusted it with (:mod:`toolbox.core.trust`)."""

    def __str__(self) -> str:  # PermissionError would format (errno, strerror)
        return str(self.args[0]) if self.args else ""


class UntrustedImportError(TrustError):
    """A data file names code (``"module:function"``) in a module that is not trusted; nothing was imported."""


class UntrustedPathError(TrustError):
    """A data file names a file outside its own folder and outside every allowed folder; nothing was read."""


class CacheError(ToolboxError, PermissionError):
    """The compiled-loop cache folder may not be used: not this user's, or writable by group or others."""

    def __str__(self) -> str:  # PermissionError would format (errno, strerror)
        return str(self.args[0]) if self.args else ""


class CacheSettingError(ToolboxError, ValueError):
    """A setting of the compiled-loop cache (``VPMFF_CACHE_MAX_MB``, ``--max-mb``) is not a valid value."""


class StabilityWarning(UserWarning):
    """A frozen-theta closed loop is unstable somewhere inside the theta bounds."""


class IdentificationWarning(UserWarning):
    """The identification of theta can drift without bound on this plant (an open-loop QS on a double
    integrator: :func:`toolbox.assembly.validate.check_identification`)."""


class RunWarning(UserWarning):
    """A finished run's metrics say something is wrong with it (:mod:`toolbox.run.diagnostics`).  ``code`` is what
    ``metrics.json`` (``"warnings"``) and a sweep's ``warnings`` column record; filter the class to silence it."""

    code: str = ""


class BoundWarning(RunWarning):
    """theta_hat sat at a bound for more than :data:`toolbox.run.diagnostics.BOUND_SHARE` of the run."""

    code = "theta_at_bound"


class RingingWarning(RunWarning):
    """``|u_ff|`` after the inverse's start-up far above what the inverse asks at theta = 1: a ringing inverse."""

    code = "u_ff_ringing"


class TrackingLossWarning(RunWarning):
    """RMS e is a large share of the reference's own RMS: the loop lost the reference."""

    code = "tracking_lost"


def check_table_keys(table, where: str, known: tuple[str, ...], required: tuple[str, ...] = (),
                     context: str = "") -> None:
    """A settings table must be a mapping with only ``known`` keys and every ``required`` one
    (ScenarioTypeError / ScenarioKeyError, naming ``where``): the one key check of every settings table
    (:func:`toolbox.core.schema.check_table` is its front); ``context`` follows the key in the message (" for
    kind 'sine'")."""
    if not isinstance(table, Mapping):
        raise ScenarioTypeError(f"{where}: expected a table with keys {', '.join(known)}, got {table!r}")
    for k in table:
        if k not in known:
            raise ScenarioKeyError(f"{where}: unknown key {k!r}{context}; expected one of {', '.join(known)}")
    for k in required:
        if k not in table:
            raise ScenarioKeyError(f"{where}: missing required key {k!r}{context}")
