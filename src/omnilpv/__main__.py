"""``python -m omnilpv``: the command line."""

from .cli import entry_point

entry_point()
