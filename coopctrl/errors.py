"""Exceptions raised by coopctrl.

Every error a user can cause derives from :class:`CoopCtrlError`; the message names the
offending value and what was expected, so the command line can print it on one line.
"""

from __future__ import annotations

from collections.abc import Iterable


class CoopCtrlError(Exception):
    """Base class of every error coopctrl raises on purpose."""


class ModelError(CoopCtrlError):
    """A robot or object description cannot be loaded or does not fit the task."""


class UrdfError(ModelError):
    """A URDF file is missing or does not parse."""


class RobotNotFoundError(ModelError):
    """An example-robot-data model name is not known."""


class FrameNotFoundError(ModelError):
    """A frame (or link) named by the user does not exist in a model."""

    def __init__(
        self, frame: str, model_name: str, existing: Iterable[str], hint: str = ""
    ) -> None:
        names = ", ".join(sorted(set(existing)))
        super().__init__(
            f"frame '{frame}' does not exist in model '{model_name}'{hint}; frames: {names}"
        )
        self.frame = frame
        self.model_name = model_name


class DimensionError(ModelError):
    """An arm's number of degrees of freedom does not match the task space, or a shape is off."""


class ParameterError(CoopCtrlError):
    """An inertial parameter name is malformed or names a body that does not exist."""


class GainError(CoopCtrlError):
    """A gain, tolerance or physical constant is outside its allowed range."""


class SingularityError(CoopCtrlError):
    """A Jacobian that must be inverted is singular (or nearly so)."""


class StateError(CoopCtrlError):
    """A state or measurement contains NaN or infinite values, or has the wrong shape."""


class DivergenceError(CoopCtrlError):
    """A simulation left the region where its results mean anything."""


class ScenarioError(CoopCtrlError):
    """A scenario file or override is malformed or names an unknown key."""


class ReachabilityError(CoopCtrlError):
    """A desired motion cannot be reached by an arm (inverse kinematics failed)."""


class JointLimitError(ReachabilityError):
    """A desired motion needs a joint beyond its position limits."""


def require_positive(name: str, value: float, *, owner: str = "") -> float:
    """Return ``value`` as float, or raise :class:`GainError` unless it is finite and > 0."""
    value = float(value)
    if not (value > 0.0 and value < float("inf")):
        where = f"{owner}: " if owner else ""
        raise GainError(f"{where}{name} must be a finite number > 0, got {value!r}")
    return value


def require_nonnegative(name: str, value: float, *, owner: str = "") -> float:
    """Return ``value`` as float, or raise :class:`GainError` unless it is finite and >= 0."""
    value = float(value)
    if not (value >= 0.0 and value < float("inf")):
        where = f"{owner}: " if owner else ""
        raise GainError(f"{where}{name} must be a finite number >= 0, got {value!r}")
    return value
