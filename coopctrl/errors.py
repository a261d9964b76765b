"""Exceptions raised by coopctrl.

Every error a user can cause derives from :class:`CoopCtrlError`; the message names the
offending value and what was expected, so the command line can print it on one line. The
facts are kept as attributes too (``key``, ``value`` and what each subclass adds), so that
code (a sweep, a script) can react to them without reading the message.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class CoopCtrlError(Exception):
    """Base class of every error coopctrl raises on purpose.

    ``key`` names the offending input (a scenario key such as ``gains.K_db``, an argument
    such as ``duration``) and ``value`` holds it, when there is one.
    """

    def __init__(self, message: str = "", *, key: str | None = None, value: Any = None) -> None:
        super().__init__(message)
        self.key = key
        self.value = value


class ModelError(CoopCtrlError):
    """A robot or object description cannot be loaded or does not fit the task."""


class UrdfError(ModelError):
    """A URDF file is missing or does not parse."""


class InertiaError(ModelError):
    """A moving body of a model has no physical mass or inertia (named in ``link``)."""

    def __init__(self, message: str, *, link: str, model_name: str, value: Any = None) -> None:
        super().__init__(message, key=link, value=value)
        self.link = link
        self.model_name = model_name


class PlacementError(ModelError):
    """A base placement or gravity vector is not finite, rigid or right-handed."""


class RobotNotFoundError(ModelError):
    """An example-robot-data model name is not known."""


class FrameNotFoundError(ModelError):
    """A frame (or link) named by the user does not exist in a model."""

    def __init__(
        self, frame: str, model_name: str, existing: Iterable[str], hint: str = ""
    ) -> None:
        names = ", ".join(sorted(set(existing)))
        super().__init__(
            f"frame '{frame}' does not exist in model '{model_name}'{hint}; frames: {names}",
            key=frame,
            value=frame,
        )
        self.frame = frame
        self.model_name = model_name


class DimensionError(ModelError):
    """An arm's number of degrees of freedom does not match the task space, or a shape is off."""


class ParameterError(CoopCtrlError):
    """An inertial parameter name is malformed or names a body that does not exist."""


class GainError(CoopCtrlError):
    """A gain, tolerance, time span (a run's duration) or physical constant is outside its
    allowed range."""


class SingularityError(CoopCtrlError):
    """A Jacobian that must be inverted is singular (or nearly so)."""


class StateError(CoopCtrlError):
    """A state or measurement contains NaN or infinite values, or has the wrong shape."""


class DivergenceError(CoopCtrlError):
    """A simulation left the region where its results mean anything."""


class ScenarioError(CoopCtrlError):
    """A scenario file or override is malformed or names an unknown key."""


class UnknownKeyError(ScenarioError):
    """A scenario names a key its table does not take; ``known`` lists those it does."""

    def __init__(self, key: str, table: str, known: Iterable[str]) -> None:
        self.known = tuple(known)
        super().__init__(
            f"unknown scenario key '{key}': {table} takes {', '.join(self.known) or 'no keys'}",
            key=key,
        )


class MissingKeyError(ScenarioError):
    """A scenario leaves out a key that has no default."""

    def __init__(self, key: str, expected: str) -> None:
        super().__init__(f"scenario key '{key}' is missing: expected {expected}", key=key)
        self.expected = expected


class ScenarioValueError(ScenarioError):
    """A scenario key holds a value of the wrong type, size or range (``expected`` says what)."""

    def __init__(self, key: str, value: Any, expected: str, detail: str = "") -> None:
        super().__init__(
            f"scenario key '{key}' must be {expected}, got {_shown(value)}{detail}",
            key=key,
            value=value,
        )
        self.expected = expected


class BudgetError(ScenarioError):
    """A run would need more memory or compute than allowed; the estimate is in the message.

    ``needed`` and ``limit`` are in ``unit`` (bytes, RK4 steps, IK calls); ``what`` says
    what was estimated.
    """

    def __init__(self, what: str, needed: float, limit: float, unit: str, hint: str) -> None:
        super().__init__(
            f"{what} needs {_amount(needed, unit)}, more than the limit of"
            f" {_amount(limit, unit)} ({hint})",
            key=what,
            value=needed,
        )
        self.what = what
        self.needed = needed
        self.limit = limit
        self.unit = unit


class SweepSpecError(CoopCtrlError):
    """A sweep spec (coopctrl.sweepspec) is malformed: ``key`` names the spec's entry."""

    def __init__(self, where: str, key: str, value: Any, expected: str) -> None:
        super().__init__(
            f"{where}: sweep key '{key}' must be {expected}, got {_shown(value)}",
            key=key,
            value=value,
        )
        self.expected = expected


class SweepSpecFileError(SweepSpecError):
    """A sweep spec file that cannot be read, or is not TOML."""

    def __init__(self, path: str, problem: str) -> None:
        CoopCtrlError.__init__(self, f"sweep spec {path}: {problem}", key="spec", value=path)
        self.expected = "a readable TOML file"


class ReachabilityError(CoopCtrlError):
    """A desired motion cannot be reached by an arm (inverse kinematics failed).

    ``roll``, when known, is a rotation vector in the tool frame [rad] with which the
    pose would be reached within the joint limits (a tool roll about one of its axes).
    """

    def __init__(
        self, message: str = "", *, key: str | None = None, value: Any = None, roll: Any = None
    ) -> None:
        super().__init__(message, key=key, value=value)
        self.roll = roll


class JointLimitError(ReachabilityError):
    """A desired motion needs a joint beyond its position limits."""


class RunFolderError(CoopCtrlError):
    """A folder holds no complete run, or a run that cannot be read or played."""


class OutputError(CoopCtrlError):
    """An output path (``--out``, ``--html``) cannot be written."""


class PlantError(CoopCtrlError):
    """A plant object lacks what the loop needs from it."""


class ViewerError(CoopCtrlError):
    """The meshcat viewer could not be started."""


class DependencyError(CoopCtrlError):
    """An optional dependency a command needs (an extra of coopctrl) is not installed."""


def require_positive(name: str, value: float, *, owner: str = "") -> float:
    """Return ``value`` as float, or raise :class:`GainError` unless it is finite and > 0."""
    value = float(value)
    if not (value > 0.0 and value < float("inf")):
        where = f"{owner}: " if owner else ""
        raise GainError(
            f"{where}{name} must be a finite number > 0, got {value!r}", key=name, value=value
        )
    return value


def require_nonnegative(name: str, value: float, *, owner: str = "") -> float:
    """Return ``value`` as float, or raise :class:`GainError` unless it is finite and >= 0."""
    value = float(value)
    if not (value >= 0.0 and value < float("inf")):
        where = f"{owner}: " if owner else ""
        raise GainError(
            f"{where}{name} must be a finite number >= 0, got {value!r}", key=name, value=value
        )
    return value


def _shown(value: Any) -> str:
    """A value as the message shows it: short, on one line."""
    text = repr(value)
    return text if len(text) <= 80 else f"{text[:77]}..."


def _amount(value: float, unit: str) -> str:
    """``value`` in ``unit``; bytes in binary multiples (2.0 GiB)."""
    if unit == "bytes":
        for scale, name in ((2**40, "TiB"), (2**30, "GiB"), (2**20, "MiB"), (2**10, "KiB")):
            if value >= scale:
                return f"{value / scale:.3g} {name}"
        return f"{value:.0f} bytes"
    return f"{value:.3g} {unit}"
