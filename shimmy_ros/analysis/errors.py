"""Exceptions of the analysis package, rooted in :class:`shimmy_ros.core.errors.ShimmyError`."""

from __future__ import annotations

from shimmy_ros.core.errors import ShimmyError


class AnalysisError(ShimmyError):
    """Base class of the analysis package's errors."""


class RecordingAnalysisError(AnalysisError, ValueError):
    """A recording lacks a topic or field, or holds too little steady-state data to analyse."""


class ExperimentError(AnalysisError, ValueError):
    """An experiment file or schedule is invalid; the message names the key and the value."""


class PipelineError(AnalysisError, RuntimeError):
    """A process of the end-to-end pipeline failed to start, stalled or exited with an error."""
