"""Exceptions of the physics core, rooted in :class:`ShimmyError`."""

from __future__ import annotations


class ShimmyError(Exception):
    """Base class of every error the project raises on purpose."""


class ConfigError(ShimmyError, ValueError):
    """A configuration key, value or file is invalid; the message names key, value and range."""


class IntegrationError(ShimmyError):
    """A numerical integration failed (non-finite or diverging state)."""
