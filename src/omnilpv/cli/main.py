"""Command-line interface: a thin ``main(argv) -> int`` over the public API.

Exit status: 0 on success; 2 on bad input (one line on stderr naming the field or the
path); 1 when a run fails for another reason (solver trouble, a diverging loop);
130 on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
import warnings
from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np

from .._version import __version__
from ..errors import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError, OmnilpvError
from ..io import raise_if_interrupted, sigterm_unwinds
from .commands import (
    campaign,
    design,
    excite,
    export_c,
    fault_study,
    identify,
    report,
    reproduce,
    ros2_node,
    run,
    saturation_study,
    simulate,
    validate,
)
from .common import check_output_paths, report_beside, report_folder

__all__ = ["main", "entry_point", "build_parser", "COMMANDS"]

#: The subcommands, in the order ``--help`` lists them.
COMMANDS: tuple[ModuleType, ...] = (
    reproduce,
    design,
    simulate,
    run,
    campaign,
    saturation_study,
    export_c,
    report,
    validate,
    excite,
    identify,
    fault_study,
    ros2_node,
)


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad option reported like every other bad input: one line, exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"omnilpv: error: {' '.join(message.split())} (see `{self.prog} --help`)", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="omnilpv",
        description="Design, certify and simulate the switching quasi-LPV tracking controller of the "
        "four-wheeled omnidirectional robot (Rotondo, Nejjari, Puig).",
    )
    parser.add_argument("--version", action="version", version=f"omnilpv {__version__}")
    parser.add_argument(
        "--progress",
        action="store_true",
        help="progress bars even when stderr is not a terminal (default: bars on a terminal, "
        "one line per stage otherwise)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        p = sub.add_parser(command.NAME, help=command.HELP)
        command.register(p)
        report.add_report_option(p)  # every command whose --out is a folder
        p.set_defaults(run_command=command.run)
    return parser


class _StageLog:
    """Progress for logs and CI: one line per stage, no carriage returns.

    A count of runs (a campaign) gets a line at every tenth of the total instead.
    """

    def __init__(self, total: int, desc: str, unit: str) -> None:
        self.total, self.n, self.unit = total, 0, unit
        self._desc = ""
        self._reported = 0
        self.set_description(desc)

    def set_description(self, desc: str) -> None:
        raise_if_interrupted()  # each stage a checkpoint: an interrupt a C callback swallowed takes effect here
        if desc != self._desc:
            self._desc = desc
            print(f"omnilpv: {desc}", file=sys.stderr, flush=True)

    def update(self, n: int = 1) -> None:
        raise_if_interrupted()
        self.n += n
        self.refresh()

    def write(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def set_postfix_str(self, text: str) -> None:
        pass

    def refresh(self) -> None:
        if self.unit != "stages" and self.total:
            tenth = min(10, 10 * self.n // max(self.total, 1))
            if tenth > self._reported and self.n < self.total:
                self._reported = tenth
                print(f"omnilpv: {self.n} of {self.total} {self.unit} ({10 * tenth}%)", file=sys.stderr, flush=True)

    def __enter__(self) -> _StageLog:
        return self

    def __exit__(self, *exc: Any) -> None:
        if exc[0] is None and self.unit != "stages":
            print(f"omnilpv: {self.n} of {self.total} {self.unit} done", file=sys.stderr, flush=True)


class UI:
    """What a command may show: progress bars on a terminal (or with ``--progress``), stage lines elsewhere.

    ``progress(total, desc, unit=...)``: ``unit`` says what is counted ("stages", "runs");
    a bar shows "3/5 stages" and, for anything but stages, the rate in that unit ("runs/s").
    """

    def __init__(self, *, bars: bool) -> None:
        self.bars = bars

    def progress(self, total: int, desc: str, *, unit: str = "stages"):
        if self.bars:
            from tqdm import tqdm  # third-party, loaded only for a terminal

            rate = "" if unit == "stages" else ", {rate_fmt}"

            class Bar(tqdm):
                """A bar whose stages and steps are checkpoints, as :class:`_StageLog`'s."""

                def set_description(self, *args: Any, **kwargs: Any) -> None:
                    raise_if_interrupted()
                    super().set_description(*args, **kwargs)

                def update(self, *args: Any, **kwargs: Any) -> Any:
                    raise_if_interrupted()
                    return super().update(*args, **kwargs)

            return Bar(
                total=total,
                desc=desc,
                unit=f" {unit}",
                file=sys.stderr,
                dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt}" + f" {unit} "
                "[{elapsed}<{remaining}" + rate + "]",
            )
        return _StageLog(total, desc, unit)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class _WarningsOnce:
    """``warnings.showwarning`` for one command: each warning on one line, and a text once only
    (the "default" filter repeats a message raised from several places, as matplotlib's are)."""

    def __init__(self) -> None:
        self.seen: set[str] = set()

    def __call__(
        self, message: Any, category: Any, filename: str, lineno: int, file: Any = None, line: Any = None
    ) -> None:
        text = _one_line(Exception(str(message)))
        if text not in self.seen:
            self.seen.add(text)
            print(f"omnilpv: warning: {text}", file=sys.stderr)


def _os_error(exc: OSError) -> str:
    """``cannot use PATH: reason`` (both paths of a failed rename or link)."""
    paths = [str(p) for p in (getattr(exc, "filename", None), getattr(exc, "filename2", None)) if p is not None]
    where = " -> ".join(repr(p) for p in paths)
    return f"cannot use {where}: {exc.strerror}" if where and exc.strerror else _one_line(exc)


def _report(exc: BaseException) -> int:
    """The one line on stderr and the exit status for an exception that ends a command."""
    if isinstance(exc, KeyboardInterrupt):
        print("omnilpv: interrupted", file=sys.stderr)
        return 130
    if isinstance(exc, (ConfigError, DesignFileError, InfeasibleDesignError, CertificateError)):
        print(f"omnilpv: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    if isinstance(exc, OSError):
        print(f"omnilpv: error: {_os_error(exc)}", file=sys.stderr)
        return 2
    if isinstance(exc, OmnilpvError):
        print(f"omnilpv: failed: {_one_line(exc)}", file=sys.stderr)
        return 1
    if isinstance(exc, MemoryError):
        print(
            "omnilpv: failed: out of memory: make the run smaller (fewer runs, a shorter duration, a lower rate)",
            file=sys.stderr,
        )
        return 1
    if isinstance(exc, (np.linalg.LinAlgError, FloatingPointError, OverflowError)):
        print(
            f"omnilpv: failed: numerical failure ({type(exc).__name__}: {_one_line(exc)}); the problem is badly "
            "scaled: check the magnitudes of the parameters",
            file=sys.stderr,
        )
        return 1
    # a bug: one line for the user, the traceback with OMNILPV_TRACEBACK=1 for whoever fixes it
    print(
        f"omnilpv: internal error: {type(exc).__name__}: {_one_line(exc)} (a bug in omnilpv: please report it "
        "with the command line; OMNILPV_TRACEBACK=1 shows where it happened)",
        file=sys.stderr,
    )
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # argparse: --help / --version exit 0, bad options exit 2
            return int(exc.code) if isinstance(exc.code, int) else 2
        args.cli_argv = argv  # recorded in the manifests of output folders
        ui = UI(bars=args.progress or sys.stderr.isatty())
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _WarningsOnce()
            with sigterm_unwinds(force=True):
                report.check_report_target(args)
                check_output_paths(args)  # an output that is an input: refused before any work
                with report_folder(args):
                    args.run_command(args, ui)
                with report_beside(args):
                    report.report_after(args)
    except BaseException as exc:  # noqa: B036 - every ending is one line and a status, never a traceback
        if isinstance(exc, SystemExit):
            raise
        if os.environ.get("OMNILPV_TRACEBACK") and not isinstance(exc, KeyboardInterrupt):
            traceback.print_exc()
        return _report(exc)
    return 0


def entry_point() -> None:
    sys.exit(main())
