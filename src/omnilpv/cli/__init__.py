"""The ``omnilpv`` command line (see :func:`main`)."""

from .main import COMMANDS, build_parser, entry_point, main

__all__ = ["main", "entry_point", "build_parser", "COMMANDS"]
