"""Exceptions of the recording package, rooted in :class:`RecordingError`."""

from __future__ import annotations

from shimmy_ros.core.errors import ShimmyError


class RecordingError(ShimmyError):
    """Base class of every error the recording package raises on purpose."""


class MessageDefinitionError(RecordingError):
    """A message type name or ``.msg`` definition cannot be understood."""


class MessageDefinitionNotFound(MessageDefinitionError, LookupError):
    """No ``share/<pkg>/msg/<Type>.msg`` file for a type in any searched prefix."""

    def __init__(self, type_name: str, searched: list[str], needed_by: str | None = None):
        self.type_name = type_name
        self.searched = list(searched)
        self.needed_by = needed_by
        where = ", ".join(self.searched) if self.searched else "(no search path: AMENT_PREFIX_PATH is empty)"
        via = f" (needed by {needed_by})" if needed_by else ""
        super().__init__(f"no message definition for {type_name}{via}; searched: {where}")


class BagWriterError(RecordingError):
    """The bag writer was misused (closed, unknown topic, bad option) or could not write."""


class BagReadError(RecordingError):
    """A recording cannot be read or a topic in it cannot be decoded."""


class RecoveryError(RecordingError):
    """A damaged MCAP file cannot be recovered (for example: not MCAP at all)."""
