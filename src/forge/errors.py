"""Errors a user can cause. Each carries one sentence that names the fix; the CLI prints it without a traceback."""

from __future__ import annotations


class ForgeError(Exception):
    """Base class for every error FORGE raises on purpose (bad input, missing file, unknown name)."""


class ConfigError(ForgeError):
    """A configuration value, file or override is invalid."""


class UnknownTaskError(ForgeError):
    """A task name that is neither built in nor registered."""


class DamagedFileError(ForgeError, ValueError):
    """A file FORGE wrote can no longer be read (cut short, overwritten, not FORGE's). Also a
    ``ValueError``, which is what code that tolerates a damaged optional file already catches."""


class Interrupted(ForgeError):
    """The user or a scheduler stopped a long job (Ctrl-C, SIGTERM) after it saved its progress; the CLI exits with status 130."""
