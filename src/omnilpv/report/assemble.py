"""One self-contained HTML report of an output folder: ``build_report`` and ``write_report``.
The sections come from the files present (see :mod:`omnilpv.report.folder`): the
design's specification and certificate margins and the robot's parameters from a design
file; the interactive Figs. 3-5 and an animation of the robot from each trajectory CSV;
distributions, success against each factor and the worst runs (with the command that
reruns each) from a campaign; every other JSON as tables of results, every other CSV as
a table or a plot, and the folder's figures embedded. A design is shown as
``Design.load`` judges it (certified again, or refused with the reason), never as the
file says.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import html as _html
import math
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..errors import ConfigError, OmnilpvError
from ..io import read_bytes, write_text
from ..robot.params import ROBOT
from ..sim.timing import TIMING_FACTORS
from .decimate import MAX_POINTS
from .folder import Entry, FolderContents, parse_json, scan_folder
from .html import dict_table, esc, figure_html, fmt, image_html, label, page, table, value_html
from .interactive import (
    ANIMATION_FRAMES,
    animation_data,
    figure_distributions,
    figure_errors,
    figure_inputs,
    figure_paths,
    figure_success_by_factor,
    figure_timeseries,
)

__all__ = ["build_report", "write_report", "report_path", "REPORT_NAME"]

#: The report's file name inside the folder when no ``out`` is given.
REPORT_NAME = "report.html"
_MAX_TABLE_ROWS = 200
_MAX_SVG_BYTES = 2_000_000  # larger SVGs are embedded as their PNG
_MAX_PLOTTED_COLUMNS = 24  # traces of one time-series plot; the table shows as many columns
_MAX_TABLE_COLUMNS = 40
_MAX_CSV_BYTES = 100_000_000  # CSVs are read whole to be drawn; a larger one is listed only
_FIGURE_BUDGET_BYTES = 4_000_000  # figures beyond this are listed, not embedded: the file stays small
_MAX_TEXT_BYTES = 200_000  # Markdown, TOML and text files shown as text up to this size
_MAX_TRAJECTORIES = 8  # each drawn trajectory (Figs. 3-5 and the animation) adds about 0.5 MB
_MAX_DESIGNS = 8  # each design file is certified again (about 1 s each)
_MAX_SECTIONS = 200  # a folder of many files gives a page one can still open; the rest are listed
_MAX_LISTED = 2000  # rows of the table of files

# What each certificate margin is and the sign it must have (omnilpv.lpv.certificate).
_CERTIFICATE_ROWS = (
    ("min_eig_X", "> 0", "smallest eigenvalue of the common Lyapunov matrix X"),
    ("max_eig_stability_lmi", "< 0", "largest eigenvalue of the stability LMIs (44) over every vertex pair"),
    ("max_eig_region_lmi", "< 0", "largest eigenvalue of the region LMIs (45): poles in Re z < −σ"),
    ("n_vertex_lmis", "", "vertex LMIs checked"),
    ("n_samples", "", "frozen closed loops sampled on the true parameter set"),
    ("max_sampled_pole_margin", "< 0", "sampled closed loops: largest distance of a pole into the forbidden side"),
    ("max_sampled_real_part", "≤ −σ", "sampled closed loops: largest real part of a pole [1/s]"),
    ("max_sampled_lyapunov", "< 0", "sampled closed loops: the region's Lyapunov inequality with the common X"),
    ("max_sampled_abs_eig", "", "sampled closed loops: fastest pole |λ| [rad/s] (sets the minimum sample rate)"),
)


class _Page:
    """Sections, plots and animations collected while the report is built."""

    def __init__(self) -> None:
        self.sections: list[tuple[str, str, str]] = []
        self.figures: list[dict[str, Any]] = []
        self.animations: list[dict[str, Any]] = []
        self.shown: dict[str, str] = {}

    def plot(self, fig: dict[str, Any] | None) -> str:
        if fig is None:
            return ""
        ident = f"plot-{len(self.figures) + 1}"
        self.figures.append({"id": ident, **fig})
        title = _html.unescape(fig["layout"].get("title", {}).get("text", "plot"))  # plot titles are escaped
        # a figure, not an image: the plot holds the buttons of its mode bar
        return f'<div class="plot" id="{ident}" role="figure" aria-label="{esc(title)}"></div>'

    def add(self, anchor: str, title: str, body: str, entries: list[Entry] = ()) -> None:  # type: ignore[assignment]
        full = len(self.sections) >= _MAX_SECTIONS and anchor != "files"
        if not full:
            self.sections.append((anchor, title, body))
        for e in entries:
            self.shown.setdefault(e.rel, f"not shown: a report has at most {_MAX_SECTIONS} sections" if full else title)


def _badge(ok: bool, yes: str, no: str) -> str:
    return f'<span class="badge {"ok" if ok else "bad"}">{esc(yes if ok else no)}</span>'


@dataclass(frozen=True)
class _CheckedDesign:
    """A design file as ``Design.load`` judged it: the design it certified again, or why it refused the file."""

    entry: Entry
    doc: dict[str, Any] | None
    """The loaded design's own document (``Design.to_dict``: every margin recomputed), ``None`` when refused."""
    refused: str = ""
    """Why it is not shown, as a sentence."""
    checked: bool = True


def _check_design(entry: Entry) -> _CheckedDesign:
    """What ``Design.load`` concludes of a design file: nothing the file claims is shown otherwise."""
    from ..control.design import Design  # certifies the file again (LMIs, sampled closed loops, checksum)

    try:
        loaded = Design.load(entry.path)
        doc = loaded.to_dict()
    except OmnilpvError as exc:
        return _CheckedDesign(entry, None, f"Loading the file refused it: {exc}")
    except (ValueError, TypeError, ArithmeticError, RecursionError, np.linalg.LinAlgError) as exc:
        return _CheckedDesign(entry, None, f"Loading the file failed ({type(exc).__name__}: {exc})")
    if not doc.get("certificate", {}).get("passed"):
        return _CheckedDesign(entry, None, "Loading the file refused it: its certificate fails when checked again")
    return _CheckedDesign(entry, doc)


def _outside_design(contents: FolderContents) -> tuple[Entry | None, str]:
    """The design a folder's run used when it lives outside the folder (``simulate --design F``).

    The folder's manifest records the design file's path and SHA-256; the file is shown
    only if it still has that hash (else the note says why not), and then as ``Design.load``
    judges it.
    """
    if contents.of("design"):
        return None, ""
    for entry in contents.of("json"):
        data = entry.data
        if not (isinstance(data, dict) and str(data.get("format", "")).startswith("omnilpv.manifest/")):
            continue
        recorded = (data.get("inputs") or {}).get("design") if isinstance(data.get("inputs"), dict) else None
        if not isinstance(recorded, dict) or not isinstance(recorded.get("path"), str):
            continue
        path = Path(recorded["path"])
        try:
            payload = read_bytes(path, "design file")
        except OmnilpvError:
            payload = None
        if payload is None:
            return None, f"the design file {recorded['path']} recorded in {entry.rel} is not there any more"
        if hashlib.sha256(payload).hexdigest() != recorded.get("sha256"):
            return None, f"the design file {recorded['path']} has changed since this run (SHA-256 of {entry.rel})"
        design, note = parse_json(payload.decode("utf-8", errors="replace"))
        if isinstance(design, dict) and str(design.get("format", "")).startswith("omnilpv.design/"):
            return Entry(
                path,
                f"{path}",
                "design",
                len(payload),
                design,
                note=f"outside the folder; its SHA-256 is the one {entry.rel} recorded",
            ), ""
        return None, f"the design file {recorded['path']} recorded in {entry.rel} is not a design" + (
            f" ({note})" if note else ""
        )
    return None, ""


def _find_params(designs: list[_CheckedDesign], contents: FolderContents) -> tuple[dict[str, Any] | None, str]:
    """The robot's parameters: from a design that loaded, else from any JSON that records them."""
    for checked in designs:
        if checked.doc is not None:
            return checked.doc["params"], checked.entry.rel
    for entry in contents.of("json", "certified_set"):
        params = entry.data.get("params") if isinstance(entry.data, dict) else None
        if isinstance(params, dict) and "d" in params:
            return params, entry.rel
    return None, ""


def _find_u_max(contents: FolderContents, params: dict[str, Any] | None) -> float | None:
    if params and isinstance(params.get("u_max"), (int, float)) and math.isfinite(params["u_max"]):
        return float(params["u_max"])
    for entry in contents.of("json"):
        check = entry.data.get("trajectory_check") if isinstance(entry.data, dict) else None
        if isinstance(check, dict) and isinstance(check.get("u_max"), (int, float)) and math.isfinite(check["u_max"]):
            return float(check["u_max"])
    return None


# --- sections ------------------------------------------------------------------------------------------------------


def _design_badge(checked: _CheckedDesign) -> str:
    return _badge(checked.doc is not None, "certified", "refused" if checked.checked else "not checked")


def _glance(contents: FolderContents, designs: list[_CheckedDesign]) -> str:
    """The few numbers one looks at first, from whatever the folder recorded."""
    cards: list[tuple[str, str]] = []
    for checked in designs:
        cards.append((f"design {Path(checked.entry.rel).name}", _design_badge(checked)))
        if checked.doc is not None:
            cards.append(("minimum sample rate", f"{fmt(float(checked.doc['min_rate_hz']))} Hz"))
    wanted = (
        ("final_position_error_m", "final position error", 1e3, "mm", "m"),
        ("settling_time_s", "2 % settling time", 1.0, "s", "s"),
        ("time_in_saturation_s", "time in saturation", 1.0, "s", "s"),
        ("success_rate", "success rate", 1.0, "", ""),
        ("runs_done", "runs done", 1, "", ""),
    )
    for entry in contents.of("json"):
        if not isinstance(entry.data, dict):
            continue
        for key, title, scale, unit, base in wanted:
            value = entry.data.get(key)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                scaled = value * scale  # values are within a double's range (folder.parse_json)
                shown = f"{fmt(scaled)} {unit}" if math.isfinite(scaled) else f"{fmt(float(value))} {base}"
                cards.append((f"{title} ({entry.rel})", shown.strip()))
    if not cards:
        return ""
    return (
        '<div class="glance">'
        + "".join(f"<div><span class=muted>{esc(t)}</span><b>{v}</b></div>" for t, v in cards[:12])
        + "</div>"
    )


def _design_section(page_: _Page, checked: _CheckedDesign) -> None:
    entry, d = checked.entry, checked.doc
    where = f"<span class=muted>({esc(entry.rel)}{': ' + esc(entry.note) if entry.note else ''})</span>"
    if d is None:
        body = (
            f"<p>{_design_badge(checked)} {where}</p><p>{esc(checked.refused)}</p>"
            "<p class=note>Nothing this file states is shown: a design is shown only as loading it certifies "
            "it again (checksum, vertex LMIs, sampled closed loops, every section).</p>"
        )
        page_.add(f"design-{len(page_.sections)}", f"Design ({entry.rel})", body, [entry])
        return
    cert = d["certificate"]
    sigma = d["sigma"]
    part = d["partition"]
    spec_rows = [
        ("file", esc(entry.rel)),
        ("format", esc(d["format"])),
        ("LMI region", f"Re z &lt; −σ, σ = {fmt(sigma)}"),
        (
            "switching partition of the heading",
            f"{esc(part['name'])}, {fmt(part['n_regions'])} regions, offset {fmt(part['offset'])} rad",
        ),
        ("objective", esc(d["objective"])),
        ("solver", esc(d["solver"])),
        ("synthesis time [s]", fmt(d["synthesis_time_s"])),
        ("minimum controller rate [Hz]", fmt(d["min_rate_hz"])),
        ("control law", esc(d["convention"])),
        ("sha256 of the specification", f"<code>{esc(d['spec_sha256'])}</code>"),
        ("sha256 of the file's content", f"<code>{esc(d['sha256'])}</code>"),
    ]
    spec = "".join(f'<tr><th scope="row">{k}</th><td>{v}</td></tr>' for k, v in spec_rows)
    rows = []
    for key, must, meaning in _CERTIFICATE_ROWS:
        if key not in cert:
            continue
        value = cert[key]
        ok = ""
        if isinstance(value, (int, float)) and value is not None:
            if must == "> 0":
                ok = _badge(value > 0, "✓", "✗")
            elif must == "< 0":
                ok = _badge(value < 0, "✓", "✗")
            elif must == "≤ −σ":
                ok = _badge(value <= -float(sigma) + 1e-9, "✓", "✗")
        rows.append((esc(key), value_html(value), esc(must), ok, esc(meaning)))
    margins = table(
        ["margin", "value", "must be", "met", "what it is"],
        rows,
        raw=True,
        caption="Margins computed again when the report loaded the file (the file's own are not shown)",
    )
    box = d["theta_box"]
    box_html = "<h3>Scheduling-parameter box</h3>" + table(
        ["parameter", "lower bound", "upper bound"],
        [(f"ϑ{i + 1}", *b) for i, b in enumerate(box)],
        caption="bounds of the quasi-LPV scheduling parameters over which the vertex LMIs hold",
    )
    gains = []
    for i, region in enumerate(d["regions"]):
        inner = [f"<p>vertex {j + 1}: K =</p>{value_html(K)}" for j, K in enumerate(region["K"])]
        gains.append(
            f"<details><summary>region {i + 1}: θ ∈ {_interval(region['theta_interval'])} rad, "
            f"polygon of (sin θ, cos θ) with vertices {_points(region['vertices'])}</summary>"
            f"{''.join(inner)}</details>"
        )
    body = (
        f"<p>{_design_badge(checked)} {where}</p>"
        f'<h3>Specification</h3><div class="scroll"><table class="kv"><tbody>{spec}</tbody></table></div>'
        f"<h3>Certificate margins</h3>{margins}{box_html}"
        + (f"<h3>Vertex gains (u = sat(uʳ − K e))</h3>{''.join(gains)}" if gains else "")
    )
    page_.add(f"design-{len(page_.sections)}", f"Design ({entry.rel})", body, [entry])


def _num(v: Any) -> str:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return f"{0.0 if abs(v) < 1e-12 else v:.4g}".replace("-", "−")
    return esc(v)


def _interval(v: Any) -> str:
    return f"[{_num(v[0])}, {_num(v[1])}]" if isinstance(v, list) and len(v) == 2 else esc(v)


def _points(v: Any) -> str:
    if not isinstance(v, list):
        return esc(v)
    return ", ".join(f"({', '.join(_num(c) for c in p)})" if isinstance(p, list) else esc(p) for p in v)


def _robot_section(page_: _Page, params: dict[str, Any], source: str) -> None:
    meaning = {name: f.doc for name, f in ROBOT.fields.items()}  # Table 1: name, meaning and unit
    rows = [(esc(k), value_html(v), esc(meaning.get(k, ""))) for k, v in params.items()]
    page_.add(
        "robot",
        "Robot",
        table(
            ["parameter", "value", "meaning [unit]"],
            rows,
            raw=True,
            caption=f"Table 1 of the paper's names; values from {source}",
        ),
    )


def _certified_set_section(page_: _Page, entry: Entry, designs: list[_CheckedDesign]) -> None:
    """An ellipsoid file: called certified only when a design of the folder that loaded certifies that very set."""
    d = dict(entry.data)
    desc = d.pop("description", "")
    X = d.pop("X", None)
    d.pop("certificate", None)  # the file's own claim; the design's saturation section is checked on load
    by = next(
        (
            c
            for c in designs
            if c.doc is not None and "saturation_certificate" in c.doc and c.doc["X"] == X and X is not None
        ),
        None,
    )
    if by is None:
        head = (
            f"<p>{_badge(False, '', 'not certified')} No design of this folder that loads certifies this set "
            "(its X is not the X of a saturation-aware design that loading certified again): what it states "
            "is shown as the file states it.</p>"
        )
        title = f"Ellipsoid ({entry.rel})"
    else:
        head = (
            f"<p>{_badge(True, 'certified', '')} by the design {esc(by.entry.rel)}: its X, and the design's "
            "saturation section certified again when the report loaded it.</p>"
        )
        title = f"Certified set ({entry.rel})"
    body = head + (f"<p>{esc(desc)}</p>" if desc else "") + dict_table(d) + "<p class=note>X itself is in the file.</p>"
    page_.add(f"certified-set-{len(page_.sections)}", title, body, [entry])


def _duplicated(header: list[str]) -> list[str]:
    names = [h.strip() for h in header]
    return sorted({n for n in names if names.count(n) > 1}) if len(set(names)) != len(names) else []


def _read_numeric_csv(entry: Entry) -> dict[str, np.ndarray] | None:
    """The columns of a numeric CSV; ``None`` (then shown as a table) if not numeric, too large or ambiguous."""
    if entry.size > _MAX_CSV_BYTES or _duplicated(entry.data):
        return None
    try:
        values = np.loadtxt(entry.path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    header = [h.strip() for h in entry.data]
    if values.shape[1] != len(header) or values.shape[0] < 2:
        return None
    return {name: np.ascontiguousarray(values[:, i]) for i, name in enumerate(header)}


def _trajectory_section(page_: _Page, entry: Entry, params: dict[str, Any] | None, u_max: float | None) -> bool:
    cols = _read_numeric_csv(entry)
    if cols is None:
        return False
    n = len(cols["t"])
    if params and isinstance(params.get("d"), (int, float)):
        d, d_note = float(params["d"]), f"d = {params['d']:g} m from the robot's parameters"
    else:
        d, d_note = 0.089, "d = 0.089 m, the paper's robot: the folder does not record the robot"
    anim_id = f"anim-{len(page_.animations) + 1}"
    page_.animations.append({"id": anim_id, **animation_data(cols, d)})
    decimation = (
        f"{n:,} samples; each trace drawn with at most {MAX_POINTS:,} points, keeping the smallest and the "
        "largest value of every equal stretch of samples (so peaks and saturation show at their true height)"
        if n > MAX_POINTS
        else f"{n:,} samples, all drawn"
    )
    anim = (
        f'<div class="anim" id="{anim_id}"><h3>The robot from above</h3>'
        '<canvas role="img" aria-label="top view of the robot and its reference"></canvas>'
        '<div class="controls"><button class="play" type="button">play</button>'
        '<label>speed <select class="speed"><option value="0.5">0.5×</option><option value="1" selected>1×'
        '</option><option value="2">2×</option><option value="5">5×</option></select></label>'
        '<input type="range" min="0" value="0" step="1" aria-label="time">'
        '<label><input type="checkbox" class="follow"> follow the robot</label></div>'
        '<p class="key"><span><i class="k-des"></i>desired</span>'
        '<span><i class="k-ref"></i>reference model (dashed: its pose)</span>'
        '<span><i class="k-robot"></i>robot (chassis, path)</span>'
        '<span><i class="k-wheel"></i>wheels</span>'
        '<span><i class="k-head"></i>heading</span></p>'
        f"<output></output><p class=note>{min(n, ANIMATION_FRAMES):,} frames uniform in time; chassis drawn to "
        f"scale, {esc(d_note)}.</p></div>"
    )
    body = (
        f"<p class=note>From <code>{esc(entry.rel)}</code>: {decimation}.</p>"
        + page_.plot(figure_paths(cols))
        + page_.plot(figure_errors(cols))
        + page_.plot(figure_inputs(cols, u_max))
        + anim
    )
    page_.add(f"trajectory-{len(page_.sections)}", f"Trajectory ({entry.rel})", body, [entry])
    return True


def _timeseries_section(page_: _Page, entry: Entry) -> bool:
    cols = _read_numeric_csv(entry)
    if cols is None:
        return False
    names = list(cols)
    t = cols.pop(names[0])
    drawn = dict(list(cols.items())[:_MAX_PLOTTED_COLUMNS])
    fig = figure_timeseries(f"{entry.rel}", t, drawn, label(names[0]) if names[0] != "t" else "t [s]")
    note = (
        f"<p class=note>{len(t):,} rows; traces decimated to at most {MAX_POINTS:,} points (minimum and maximum "
        "kept)"
        + (f"; the first {_MAX_PLOTTED_COLUMNS} of {len(cols)} columns drawn" if len(cols) > len(drawn) else "")
        + ".</p>"
    )
    page_.add(f"series-{len(page_.sections)}", f"Time series ({entry.rel})", note + page_.plot(fig), [entry])
    return True


def _csv_table(entry: Entry) -> str:
    try:
        with entry.path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, [])
            rows: list[list[Any]] = []
            total = 0
            for row in reader:
                total += 1
                if len(rows) < _MAX_TABLE_ROWS:
                    rows.append([_number_or_text(c) for c in row])
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        return f"<p class=note>cannot read {esc(entry.rel)}: {esc(exc)}</p>"
    notes = []
    if total > _MAX_TABLE_ROWS:
        notes.append(f"first {_MAX_TABLE_ROWS} of {total:,} rows")
    if len(header) > _MAX_TABLE_COLUMNS:
        notes.append(f"first {_MAX_TABLE_COLUMNS} of {len(header):,} columns")
    twice = _duplicated(header)
    if twice:
        notes.append("not drawn: columns named more than once (" + ", ".join(twice[:5]) + ")")
    if entry.size > _MAX_CSV_BYTES:
        notes.append(f"not drawn: over {_MAX_CSV_BYTES // 1_000_000} MB")
    more = f"<p class=note>{esc('; '.join(notes))}</p>" if notes else ""
    return table([label(h) for h in header[:_MAX_TABLE_COLUMNS]], [r[:_MAX_TABLE_COLUMNS] for r in rows]) + more


def _number_or_text(cell: str) -> Any:
    if cell == "":
        return None
    try:
        return int(cell)
    except ValueError:
        try:
            return float(cell)
        except ValueError:
            return cell


def _campaign_section(page_: _Page, contents: FolderContents, folder_arg: str) -> None:
    from ..studies.campaign import load_results  # the reader of the campaign's own chunk files

    table_ = load_results(contents.root)
    runs = contents.of("campaign_runs")
    if table_.num_rows == 0:
        page_.add("campaign", "Campaign", "<p>No finished runs yet (runs/ is empty).</p>", runs)
        return
    cols = {name: np.asarray(table_.column(name).to_numpy(zero_copy_only=False)) for name in table_.column_names}
    spec = next((e.data for e in contents.of("campaign_spec") if isinstance(e.data, dict)), {})
    threshold = spec.get("success_threshold_m")
    success = cols["success"].astype(bool)
    head = (
        f"<p><b>{success.sum():,}</b> of <b>{success.size:,}</b> runs succeeded "
        f"({100 * success.mean():.1f} %)"
        + (f", success: final position error &lt; {fmt(threshold)} m" if threshold is not None else "")
        + f"; {esc(spec.get('runs', '?'))} runs in the spec.</p>"
    )
    groups = []
    names = {
        "uncertainty_level": "parameter spread",
        "noise_level": "noise level",
        "rate_hz": "controller rate [Hz]",
        "delay_samples": "input delay [samples]",
        "trajectory": "trajectory",
    }
    # the controller hardware's factors, where the campaign varies them
    names.update({f: t for f, t in TIMING_FACTORS.items() if f in cols and np.unique(cols[f]).size > 1})
    for factor, title in names.items():
        if factor in cols:
            levels = np.unique(cols[factor])
            groups.append(
                (
                    title,
                    [(f"{v:g}", int(success[cols[factor] == v].sum()), int(np.sum(cols[factor] == v))) for v in levels],
                )
            )
    if "fault_wheel" in cols:
        faulty = cols["fault_wheel"] >= 0
        groups.append(
            (
                "wheel fault",
                [
                    (name, int(success[mask].sum()), int(mask.sum()))
                    for name, mask in (("none", ~faulty), ("faulty", faulty))
                    if mask.any()
                ],
            )
        )
    order = np.argsort(-np.nan_to_num(cols["final_position_error_m"], nan=np.inf))[:10]
    shown = [
        c
        for c in (
            "run",
            "seed",
            "trajectory",
            "uncertainty_level",
            "noise_level",
            "rate_hz",
            "delay_samples",
            *(f for f in TIMING_FACTORS if f in cols and np.unique(cols[f]).size > 1),
            "fault_wheel",
            "fault_gain",
            "fault_time_s",
            "final_position_error_m",
            "rms_position_error_m",
            "time_in_saturation_s",
            "status",
        )
        if c in cols
    ]
    rows = []
    for k in order:
        command = f"omnilpv campaign rerun {shlex.quote(folder_arg)} --run {int(cols['run'][k])}"
        cells = [fmt(_cell_value(cols[c][k])) for c in shown]
        rows.append(
            cells[:1]
            + [
                f'<code class="cmd">{esc(command)}</code> '
                f'<button type="button" class="copy" data-text="{esc(command)}">copy</button>'
            ]
            + cells[1:]
        )
    worst = table(
        [label(shown[0]), "reproduce it (copy, paste in a shell)"] + [label(c) for c in shown[1:]],
        rows,
        raw=True,
        caption="The 10 runs of largest final position error (NaN: diverged), worst first",
    )
    body = (
        head
        + page_.plot(figure_distributions(cols, threshold))
        + page_.plot(figure_success_by_factor(groups))
        + "<h3>The worst runs</h3>"
        + worst
        + "<p class=note>A rerun draws the run's inputs again from its seed and writes its figures under "
        "<code>reruns/</code>; a report made afterwards shows them.</p>"
    )
    page_.add("campaign", "Campaign", body, runs + contents.of("campaign_spec"))


def _cell_value(v: Any) -> Any:
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _figures_section(page_: _Page, contents: FolderContents) -> None:
    """The folder's figures as images (an SVG as ``<img>`` runs no script and loads nothing), within a size budget."""
    stems: dict[str, dict[str, Entry]] = {}
    for e in contents.of("png", "svg", "gif"):
        stems.setdefault(e.rel.rsplit(".", 1)[0], {})[e.kind] = e
    used = 0
    parts: list[str] = []
    skipped: list[Entry] = []
    for stem, kinds in stems.items():
        body, chosen = None, None
        for kind, mime, limit in (
            ("svg", "image/svg+xml", _MAX_SVG_BYTES),
            ("png", "image/png", _FIGURE_BUDGET_BYTES),
            ("gif", "image/gif", _FIGURE_BUDGET_BYTES),
        ):
            entry = kinds.get(kind)
            if entry is None or entry.size > limit or used + entry.size * 4 // 3 > _FIGURE_BUDGET_BYTES:
                continue
            try:
                payload = read_bytes(entry.path, "figure")
            except OmnilpvError:
                continue
            body, chosen = image_html(payload, mime, f"figure {Path(stem).name} of the folder ({entry.rel})"), entry
            break
        if body is None or chosen is None:
            skipped.extend(kinds.values())
            continue
        used += len(body)
        others = ", ".join(e.rel for e in kinds.values() if e is not chosen)
        parts.append(figure_html(f"{chosen.rel}" + (f" (also {others})" if others else ""), body))
        for e in kinds.values():
            page_.shown.setdefault(e.rel, "Figures")
    if skipped:
        parts.append(
            "<p class=note>Not embedded (over the report's size budget of "
            f"{_FIGURE_BUDGET_BYTES // 1_000_000} MB of figures, or unreadable): "
            + ", ".join(esc(e.rel) for e in skipped)
            + "</p>"
        )
    if parts:
        page_.add("figures", "Figures of the folder", "".join(parts))


def _files_section(page_: _Page, contents: FolderContents) -> None:
    rows = [
        (esc(e.rel), esc(e.kind.replace("_", " ")), fmt(e.size), esc(page_.shown.get(e.rel, e.note or "listed only")))
        for e in contents.entries[:_MAX_LISTED]
    ]
    if len(contents.entries) > _MAX_LISTED:
        rows.append(("…", "", "", f"{len(contents.entries) - _MAX_LISTED:,} more files not listed"))
    left_out = [e for e in contents.entries if e.note and e.rel not in page_.shown][:_MAX_LISTED]
    notes = (
        "<p>Left out of this report:</p><ul>"
        + "".join(f"<li><code>{esc(e.rel)}</code>: {esc(e.note)}</li>" for e in left_out)
        + "</ul>"
        if left_out
        else ""
    )
    page_.add("files", "Files", notes + table(["file", "kind", "bytes", "shown in"], rows, raw=True))


def build_report(folder: str | Path, *, title: str | None = None, exclude: tuple[Path, ...] = ()) -> str:
    """The HTML report of an output folder, as text.

    Parameters
    ----------
    folder : path
        A folder written by ``omnilpv`` (``reproduce``, ``run``, ``simulate``, ``campaign``,
        ``saturation-study``, or any with the same kinds of file).
    title : str, optional
        The page's title (default: the folder's name).
    exclude : tuple of paths
        Files to leave out (the report itself when it is written inside the folder).

    Raises
    ------
    ConfigError
        When ``folder`` is not a folder.
    """
    import plotly.offline  # the bundled plotly.js, embedded whole: the report works offline

    contents = scan_folder(folder, exclude=exclude)
    folder_arg = str(Path(folder).resolve())
    page_ = _Page()
    outside, outside_note = _outside_design(contents)
    design_files = contents.of("design") + ([outside] if outside else [])
    designs = [_check_design(e) for e in design_files[:_MAX_DESIGNS]]
    designs += [
        _CheckedDesign(e, None, f"Not checked: a report certifies its first {_MAX_DESIGNS} design files only.", False)
        for e in design_files[_MAX_DESIGNS:]
    ]
    params, params_source = _find_params(designs, contents)
    u_max = _find_u_max(contents, params)
    for checked in designs:
        _design_section(page_, checked)
    if params is not None:
        _robot_section(page_, params, params_source)
    for entry in contents.of("certified_set"):
        _certified_set_section(page_, entry, designs)
    trajectories = contents.of("trajectory")
    for entry in trajectories[:_MAX_TRAJECTORIES]:
        if not _trajectory_section(page_, entry, params, u_max):
            page_.add(f"table-{len(page_.sections)}", f"Table ({entry.rel})", _csv_table(entry), [entry])
    if len(trajectories) > _MAX_TRAJECTORIES:
        page_.add(
            "more-trajectories",
            "More trajectories",
            "<p class=note>Only the first "
            f"{_MAX_TRAJECTORIES} trajectories are drawn (about 0.5 MB each); not drawn: "
            + ", ".join(f"<code>{esc(e.rel)}</code>" for e in trajectories[_MAX_TRAJECTORIES:])
            + "</p>",
        )
    if contents.campaign:
        _campaign_section(page_, contents, folder_arg)
    provenance: list[Entry] = []  # manifests: which command wrote the folder, from which inputs
    for entry in contents.of("json", "campaign_spec"):
        if contents.campaign and entry.kind == "campaign_spec":
            body = "<details><summary>the campaign's specification</summary>" + dict_table(entry.data) + "</details>"
        elif isinstance(entry.data, dict) and str(entry.data.get("format", "")).startswith("omnilpv.manifest/"):
            provenance.append(entry)
            continue
        else:
            body = value_html(entry.data) if not isinstance(entry.data, dict) else dict_table(entry.data)
        page_.add(f"results-{len(page_.sections)}", f"Results ({entry.rel})", body, [entry])
    csv_stems = {e.rel.rsplit(".", 1)[0] for e in contents.of("table", "timeseries", "trajectory")}
    for entry in contents.of("timeseries"):
        if not _timeseries_section(page_, entry):
            page_.add(f"table-{len(page_.sections)}", f"Table ({entry.rel})", _csv_table(entry), [entry])
    for entry in contents.of("table"):
        page_.add(f"table-{len(page_.sections)}", f"Table ({entry.rel})", _csv_table(entry), [entry])
    for entry in contents.of("markdown", "text"):
        if entry.size > _MAX_TEXT_BYTES:
            continue
        if entry.kind == "markdown" and entry.rel.rsplit(".", 1)[0] in csv_stems:
            page_.shown.setdefault(entry.rel, "the table of the CSV of the same name")
            continue
        try:
            text = entry.path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            continue
        kind = "Notes" if entry.kind == "markdown" else "Text"
        page_.add(f"text-{len(page_.sections)}", f"{kind} ({entry.rel})", f"<pre>{esc(text)}</pre>", [entry])
    _figures_section(page_, contents)
    for entry in provenance:
        page_.add(f"provenance-{len(page_.sections)}", f"Provenance ({entry.rel})", dict_table(entry.data), [entry])
    _files_section(page_, contents)

    name = title or f"omnilpv report: {contents.root.resolve().name}"
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    kind = (
        "robustness campaign"
        if contents.campaign
        else "design and closed-loop run"
        if contents.of("design") and contents.of("trajectory")
        else "closed-loop run"
        if contents.of("trajectory")
        else "results"
    )
    header = (
        f"<header><h1>{esc(name)}</h1><p class=muted>{esc(kind)} · folder <code>{esc(folder_arg)}</code> · "
        f"{len(contents.entries)} files · made {now} by omnilpv {esc(__version__)}; "
        "works offline, nothing outside this file is used.</p>"
        + (f"<p class=note>No design shown: {esc(outside_note)}.</p>" if outside_note else "")
        + _glance(contents, designs)
        + "</header>"
    )
    sections = "".join(f'<section id="{esc(a)}"><h2>{esc(t)}</h2>{b}</section>' for a, t, b in page_.sections)
    footer = (
        "<footer><p class=muted>Rotondo, Nejjari, Puig: model reference switching quasi-LPV control of a "
        "four-wheeled omnidirectional robot. Figure numbers are the paper's.</p></footer>"
    )
    kinds = [t.split(" (")[0] for _, t, _ in page_.sections]
    nav = [
        (a, k if kinds.count(k) == 1 else Path(t[len(k) + 2 : -1]).name)
        for (a, t, _), k in zip(page_.sections, kinds, strict=False)
    ]
    return page(
        title=name,
        nav=nav,
        body=header + f"<main>{sections}</main>" + footer,
        figures=page_.figures,
        animations=page_.animations,
        plotly_js=plotly.offline.get_plotlyjs(),
        generator=f"omnilpv {__version__}",
    )


def report_path(folder: str | Path, out: str | Path | None, *, folder_exists: bool = True) -> Path:
    """Where the report goes (``folder/report.html`` by default), checked before any work.

    ``folder_exists=False``: the folder is yet to be written (``--report`` of a command).

    Raises
    ------
    ConfigError
        When the target exists and is not a regular file, or a folder does not exist.
    """
    if folder_exists and not Path(folder).is_dir():
        raise ConfigError(f"report: {str(folder)!r} is not a folder (give an output folder written by omnilpv)")
    target = Path(folder) / REPORT_NAME if out is None else Path(out)
    if target.exists() and not target.is_file():
        raise ConfigError(f"--out {str(target)!r} exists and is not a regular file: name a file to write")
    if target.is_symlink():
        raise ConfigError(f"--out {str(target)!r} is a symbolic link: name a regular file to write")
    if out is not None and not target.parent.is_dir():
        raise ConfigError(f"--out {str(target)!r}: its folder {str(target.parent)!r} does not exist")
    return target


def write_report(folder: str | Path, out: str | Path | None = None, *, title: str | None = None) -> Path:
    """Write the report of ``folder`` (atomically) to ``out``, by default ``folder/report.html``; returns its path."""
    target = report_path(folder, out)
    text = build_report(folder, title=title, exclude=(target,))
    return write_text(target, text)
