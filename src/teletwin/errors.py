"""The project's exception hierarchy.

Every error that crosses a boundary (a file, a message, a click, a solver that could not
answer) is a :class:`TeletwinError` subclass whose message says what was wrong, where, and
what would be valid.
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "CameraError",
    "ClockError",
    "CloudFileError",
    "ConsoleError",
    "FitError",
    "GeometryError",
    "LinkError",
    "MasterError",
    "MessageError",
    "MissionError",
    "PerceptionError",
    "RecordError",
    "RenderError",
    "SceneError",
    "SimError",
    "TeletwinError",
]


class TeletwinError(Exception):
    """Base class of every error teletwin raises on purpose."""


class GeometryError(TeletwinError):
    """A pose or rotation could not be built from the values given."""


class SceneError(TeletwinError):
    """A scene or world file is malformed; the message names the file and the field."""


class CameraError(TeletwinError):
    """A camera model is invalid, or a point cannot be projected."""


class RenderError(TeletwinError):
    """An overlay or superimposition could not be drawn."""


class CalibrationError(TeletwinError):
    """Model-based image measurement could not run on the input given."""


class PerceptionError(TeletwinError):
    """The RGB-D pipeline could not run on the input given."""


class FitError(PerceptionError):
    """A primitive could not be fitted (too few points, degenerate sample, nothing found)."""


class CloudFileError(PerceptionError):
    """A point-cloud file is malformed; the message names the file and the line."""


class SimError(TeletwinError):
    """The site simulator could not be built or run."""


class ClockError(TeletwinError):
    """A clock was given a non-finite time or asked to run backwards."""


class LinkError(TeletwinError):
    """A message or transport problem on the link between master and site."""


class MessageError(LinkError):
    """A link message failed to decode or validate.

    Attributes:
        reason: short tag used to count drops (``"not_msgpack"``, ``"unknown_kind"``,
            ``"bad_version"``, ``"missing_field"``, ``"unknown_field"``, ``"bad_field"`` …).
        field: the offending field's name, or None when the message as a whole is bad.
    """

    def __init__(self, message: str, *, reason: str, field: str | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.field = field


class MasterError(TeletwinError):
    """The master side (phantom robot, virtual force, hand controller) got unusable input."""


class MissionError(TeletwinError):
    """A mission could not be set up or run."""


class RecordError(TeletwinError):
    """A session recording could not be written or read (the path, the file, the message)."""


class ConsoleError(TeletwinError):
    """The operator console got unusable input (a click, a setting, a taken port)."""
