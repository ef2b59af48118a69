"""One module per subcommand: ``NAME``, ``HELP``, ``register(parser)`` and ``run(args, ui) -> None``.
:mod:`omnilpv.cli.main` lists them in ``COMMANDS``; a new command is a new module here
and one line there.
"""
