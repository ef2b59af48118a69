"""The package version, in one place (read by ``omnilpv --version`` and ``omnilpv.__version__``)."""

__version__ = "0.2.0"
