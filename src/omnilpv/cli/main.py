"""Command-line interface: a thin ``main(argv) -> int`` over the public API.

Exit status: 0 on success; 2 on bad input (one line on stderr naming the field or the
path); 1 when a run fails for another reason (solver trouble, a diverging loop);
130 on Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import warnings
from contextlib import contextmanager
from types import ModuleType
from typing import Any, Iterator, Sequence

from .._version import __version__
from ..errors import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError, OmnilpvError
from .commands import campaign, design, reproduce, run, saturation_study, simulate
from .commands import export_c

__all__ = ["main", "entry_point", "build_parser", "COMMANDS"]

#: The subcommands, in the order ``--help`` lists them.
COMMANDS: tuple[ModuleType, ...] = (reproduce, design, simulate, run, campaign, saturation_study, export_c)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="omnilpv",
        description="Design, certify and simulate the switching quasi-LPV tracking controller of the "
                    "four-wheeled omnidirectional robot (Rotondo, Nejjari, Puig).",
    )
    parser.add_argument("--version", action="version", version=f"omnilpv {__version__}")
    parser.add_argument("--progress", action="store_true",
                        help="progress bars even when stderr is not a terminal (default: bars on a terminal, "
                             "one line per stage otherwise)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        p = sub.add_parser(command.NAME, help=command.HELP)
        command.register(p)
        p.set_defaults(run_command=command.run)
    return parser


class _StageLog:
    """Progress for logs and CI: one line per stage, no carriage returns."""

    def __init__(self, total: int, desc: str, unit: str) -> None:
        self.total, self.n, self.unit = total, 0, unit
        self._desc = ""
        self.set_description(desc)

    def set_description(self, desc: str) -> None:
        if desc != self._desc:
            self._desc = desc
            print(f"omnilpv: {desc}", file=sys.stderr, flush=True)

    def update(self, n: int = 1) -> None:
        self.n += n

    def write(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def set_postfix_str(self, text: str) -> None:
        pass

    def refresh(self) -> None:
        pass

    def __enter__(self) -> "_StageLog":
        return self

    def __exit__(self, *exc: Any) -> None:
        if exc[0] is None and self.unit == "runs":
            print(f"omnilpv: {self.n} of {self.total} {self.unit} done", file=sys.stderr, flush=True)


class UI:
    """What a command may show: progress bars on a terminal, stage lines elsewhere."""

    def __init__(self, *, bars: bool) -> None:
        self.bars = bars

    def progress(self, total: int, desc: str, *, unit: str = "stages"):  # type: ignore[no-untyped-def]
        if self.bars:
            from tqdm import tqdm  # third-party, loaded only for a terminal

            return tqdm(total=total, desc=desc, unit=unit.rstrip("s") if unit == "stages" else unit,
                        file=sys.stderr)
        return _StageLog(total, desc, unit)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM unwinds like Ctrl-C, so temporaries are removed by the same ``finally`` blocks."""
    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _show_warning(message: Any, category: Any, filename: str, lineno: int, file: Any = None,
                  line: Any = None) -> None:
    print(f"omnilpv: warning: {_one_line(Exception(str(message)))}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help / --version exit 0, bad options exit 2
        return int(exc.code) if isinstance(exc.code, int) else 2
    ui = UI(bars=args.progress or sys.stderr.isatty())
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _show_warning
        try:
            with _sigterm_as_interrupt():
                args.run_command(args, ui)
        except KeyboardInterrupt:
            print("omnilpv: interrupted", file=sys.stderr)
            return 130
        except (ConfigError, DesignFileError, InfeasibleDesignError, CertificateError) as exc:
            print(f"omnilpv: error: {_one_line(exc)}", file=sys.stderr)
            return 2
        except OSError as exc:
            where = f" {exc.filename!s}" if getattr(exc, "filename", None) else ""
            print(f"omnilpv: error: cannot use{where}: {exc.strerror or _one_line(exc)}", file=sys.stderr)
            return 2
        except OmnilpvError as exc:
            print(f"omnilpv: failed: {_one_line(exc)}", file=sys.stderr)
            return 1
    return 0


def entry_point() -> None:
    sys.exit(main())
