"""Exceptions of omnilpv.
Every exception subclasses a built-in, so ``except ValueError`` keeps working for
callers that do not know this package. Messages name the argument, the value
received and what to do about it.
"""

from __future__ import annotations

__all__ = [
    "OmnilpvError",
    "ConfigError",
    "DesignFileError",
    "InfeasibleDesignError",
    "SolverError",
    "CertificateError",
    "SimulationError",
    "FigureError",
    "MissingExtraError",
]


class OmnilpvError(Exception):
    """Base class of every error raised on purpose by omnilpv."""


class ConfigError(OmnilpvError, ValueError):
    """A parameter, option or configuration field is out of its allowed range."""


class DesignFileError(OmnilpvError, ValueError):
    """A design file is unreadable, of another format, or was edited."""


class InfeasibleDesignError(OmnilpvError, RuntimeError):
    """The LMIs of a specification have no solution; the message says why."""


class SolverError(OmnilpvError, RuntimeError):
    """The conic solver stopped without a usable answer (numerical trouble, limits)."""


class CertificateError(OmnilpvError, RuntimeError):
    """A design failed its independent check; it must not be used."""


class SimulationError(OmnilpvError, RuntimeError):
    """A simulation kernel reported a non-finite state or another failure."""


class FigureError(OmnilpvError, RuntimeError):
    """A figure or animation could not be drawn (matplotlib failed on the data); the files written before it stand."""


class MissingExtraError(ConfigError, ImportError):
    """A feature needs an optional dependency that is not installed; the message names the extra to install."""
