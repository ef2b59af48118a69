"""Optional dependencies: the core install is light, and a feature whose extra is missing says so in one line.
:func:`require` imports an optional module or raises :class:`~omnilpv.errors.MissingExtraError`
naming the feature and the ``pip install "omnilpv[extra]"`` that brings it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import MissingExtraError

__all__ = ["EXTRAS", "require", "available"]

#: The optional extras and the importable modules each brings (pyproject.toml's optional-dependencies).
EXTRAS: dict[str, tuple[str, ...]] = {
    "mujoco": ("mujoco",),
    "campaign": ("dask", "distributed", "pyarrow"),
    "report": ("plotly",),
    "mcap": ("mcap",),
    "rosbag2": ("rosbags",),
    "ros2": ("rclpy",),
}


def available(module: str) -> bool:
    """Whether ``module`` can be imported (without raising for a missing one)."""
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


def require(module: str, *, extra: str, feature: str) -> ModuleType:
    """Import ``module``, or raise a one-line :class:`MissingExtraError` naming ``feature`` and the extra.

    Parameters
    ----------
    module : str
        The module to import, e.g. ``"mujoco"`` or ``"dask.distributed"``.
    extra : str
        The extra of ``omnilpv`` that installs it (a key of :data:`EXTRAS`).
    feature : str
        What the user asked for, in words, e.g. ``"the MuJoCo plant"``.
    """
    if extra not in EXTRAS:
        raise ValueError(f"unknown extra {extra!r}; known: {', '.join(sorted(EXTRAS))}")
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = exc.name or module
        raise MissingExtraError(
            f'{feature} needs {missing!r}, which is not installed: pip install "omnilpv[{extra}]"'
        ) from exc
