"""The command-line reference, generated from the parser the program itself uses (``omnilpv.cli.build_parser``).

Used two ways: as an mkdocs hook (``hooks:`` in ``mkdocs.yml``), it replaces the marker
``<!-- cli-reference -->`` of ``cli.md`` with the reference; run as a script, it prints the reference.
Nothing in the reference is written by hand, so it cannot drift from ``omnilpv COMMAND --help``.
"""

from __future__ import annotations

import argparse
import sys

MARKER = "<!-- cli-reference -->"


def _subparsers(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """``(name, one-line help, parser)`` of each subcommand, in the order ``--help`` lists them."""
    found = []
    for action in parser._actions:  # argparse keeps them there; it offers no public accessor
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help or "" for choice in action._choices_actions}
            for name, sub in action.choices.items():
                found.append((name, helps.get(name, ""), sub))
    return found


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _flags(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    metavar = ""
    if action.nargs != 0:
        metavar = action.metavar or action.dest.upper()
        if isinstance(metavar, tuple):
            metavar = " ".join(metavar)
        if action.nargs in ("+", "*"):
            metavar += " ..."
    return ", ".join(f"`{flag}{' ' + metavar if metavar else ''}`" for flag in action.option_strings)


def _help(action: argparse.Action) -> str:
    text = action.help or ""
    if "%(" in text:  # argparse's own substitutions, as --help shows them
        text = text % {**vars(action), "prog": "omnilpv", "default": action.default}
    if action.choices and not isinstance(action, argparse._SubParsersAction):
        text += f" (one of: {', '.join(str(c) for c in action.choices)})"
    return _cell(text)


def _section(name: str, summary: str, parser: argparse.ArgumentParser, level: int) -> list[str]:
    lines = [f"{'#' * level} `{name}`", ""]
    if summary:
        lines += [_cell(summary)[0:1].upper() + _cell(summary)[1:] + ".", ""]
    usage = " ".join(parser.format_usage().split()).removeprefix("usage: ")
    lines += ["```text", usage, "```", ""]
    if parser.description:
        lines += [_cell(parser.description), ""]
    rows = [
        a
        for a in parser._actions
        if a.help != argparse.SUPPRESS and not isinstance(a, argparse._SubParsersAction | argparse._HelpAction)
    ]
    if rows:
        lines += ["| argument | what it does |", "|---|---|"]
        lines += [f"| {_flags(a)} | {_help(a)} |" for a in rows]
        lines.append("")
    for sub_name, sub_help, sub in _subparsers(parser):
        lines += _section(f"{name} {sub_name}", sub_help, sub, min(level + 1, 6))
    return lines


def cli_reference() -> str:
    """The whole reference as Markdown: the program's options, then every command and subcommand."""
    from omnilpv.cli import build_parser

    return "\n".join(_section("omnilpv", "", build_parser(), 2))


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ANN001 (mkdocs hook signature)
    if MARKER not in markdown:
        return markdown
    return markdown.replace(MARKER, cli_reference())


if __name__ == "__main__":
    sys.stdout.write(cli_reference() + "\n")
