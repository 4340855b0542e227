"""Exceptions of the project, rooted in :class:`ShimmyError` (one tree).

* :class:`ShimmyError` — every error the project raises on purpose; the CLI and the nodes turn it
  into one line (no traceback).

  * :class:`ConfigError` (also a ``ValueError``) — a configuration key, value or file is invalid.
  * :class:`KickRefused` (also a ``ValueError``) — a kick of :class:`~shimmy_ros.core.vehicle.VehicleSim`.
  * ``shimmy_ros.recording.errors.RecordingError`` and its subclasses — bag files.
  * ``shimmy_ros.analysis.errors.AnalysisError`` and its subclasses — recordings, experiments, pipeline.
  * ``shimmy_ros.nodes.experiment_runner.StepFailed`` — a step of a scripted experiment on the nodes.

Numerical failure of an integration is not an exception: the integrators report it as a
:class:`~shimmy_ros.core.integrate.StepStatus` and :class:`~shimmy_ros.core.vehicle.VehicleSim`
counts its recoveries.
"""

from __future__ import annotations


class ShimmyError(Exception):
    """Base class of every error the project raises on purpose."""


class ConfigError(ShimmyError, ValueError):
    """A configuration key, value or file is invalid; the message names key, value and range."""


class KickRefused(ShimmyError, ValueError):
    """A kick was refused (wheel index, non-finite value, or beyond the divergence limit); the message
    names the value and the allowed range."""
