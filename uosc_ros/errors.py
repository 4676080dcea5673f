"""The package's exceptions: one base, leaves carrying what went wrong."""

from __future__ import annotations


class UoscError(Exception):
    """Base of every error this package raises on purpose."""


class MalformedInputError(UoscError, ValueError):
    """An input array or message has the wrong shape, names, or non-finite values."""


class ConfigError(UoscError, ValueError):
    """A configuration file or parameter is invalid."""
