"""``omnilpv report DIR``: one self-contained HTML report of an output folder."""

from __future__ import annotations

import argparse

from ...errors import ConfigError, OmnilpvError
from ...report import report_path, write_report
from ...report.browser import check_in_browser

NAME = "report"
HELP = "one HTML file of an output folder: design, certificate, robot, plots, animation, tables, figures"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Write one self-contained HTML report (works offline, nothing beside it) of any output folder "
        "omnilpv writes: the design's specification and certificate margins, the robot's parameters, "
        "the metrics as tables, interactive Figs. 3-5, an animation of the robot scrubbable in time, "
        "for campaigns the distributions, success against each factor and the worst runs with the "
        "command that reruns each, every table and the folder's figures."
    )
    p.add_argument("folder", metavar="DIR", help="output folder of reproduce, run, simulate, campaign, ...")
    p.add_argument("--out", metavar="FILE.html", default=None, help="report file (default: DIR/report.html)")
    p.add_argument("--title", default=None, help="title of the page (default: the folder's name)")
    p.add_argument(
        "--check",
        action="store_true",
        help="load the report in headless Chromium and say what it saw (plots drawn, console errors, "
        "network requests, load time); exit 1 if it did not render cleanly",
    )


def run(args: argparse.Namespace, ui) -> None:
    target = report_path(args.folder, args.out)
    with ui.progress(1, "writing the report") as progress:
        path = write_report(args.folder, target, title=args.title)
        progress.update()
    print(f"report written to {path} ({path.stat().st_size / 1e6:.1f} MB)")
    if args.check:
        seen = check_in_browser(path)
        print(
            f"chromium: {seen.plots} plots drawn; first paint {seen.paint_ms:.0f} ms, load {seen.load_ms:.0f} ms, "
            f"every plot drawn {seen.ready_ms:.0f} ms (main thread {seen.main_thread_s:.2f} CPU s); "
            f"{len(seen.errors)} console errors, {len(seen.requests)} requests outside the file"
        )
        for line in seen.errors + seen.requests:
            print(f"  {line}")
        if not seen.ok:
            raise OmnilpvError("the report did not render cleanly in chromium (see above)")


# --- `--report` on every command that writes a folder --------------------------------------------------------------


def add_report_option(p: argparse.ArgumentParser) -> None:
    """Give ``p`` a ``--report`` flag if its ``--out`` is a folder (``metavar="DIR"``): later commands get it too."""
    if any(a.dest == "out" and a.metavar == "DIR" for a in p._actions):  # argparse keeps no public list
        p.add_argument(
            "--report",
            action="store_true",
            help="also write DIR/report.html, one self-contained HTML report of the results (as `omnilpv report DIR`)",
        )


def check_report_target(args: argparse.Namespace) -> None:
    """Before any work: ``--report`` needs a folder, and ``DIR/report.html`` must be writable as a file."""
    if getattr(args, "report", False):
        if getattr(args, "out", None) is None:
            raise ConfigError("--report writes DIR/report.html: give --out DIR")
        report_path(args.out, None, folder_exists=False)


def report_after(args: argparse.Namespace) -> None:
    """After a command succeeded: its ``--report``."""
    if getattr(args, "report", False):
        path = write_report(args.out)
        print(f"report written to {path} ({path.stat().st_size / 1e6:.1f} MB)")
