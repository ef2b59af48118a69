"""The HTML report: generic over folders, self-contained, checked in a real (headless) Chromium.

Folders are written by the CLI itself (the Section 5 run, a short ``simulate``, a small
campaign and its rerun); what the report shows is checked against those files, read
here independently (CSV, JSON, Parquet), and against the paper (figure numbers, the
+-12 V saturation of Fig. 5).
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from test_report_attacks import AXE_JS, axe_script, serious, vnu_errors

from omnilpv.cli import main
from omnilpv.errors import ConfigError
from omnilpv.report import build_report, minmax_indices, write_report
from omnilpv.report.browser import check_in_browser, find_chromium

CHROMIUM = find_chromium()
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None,
    reason="chromium is not installed (CI installs Debian's chromium; locally: apt-get install chromium)",
)
URL = re.compile(r"https?://", re.IGNORECASE)


def _figures(html: str) -> list[dict]:
    block = re.search(r'<script type="application/json" id="report-figures">(.*?)</script>', html, re.DOTALL)
    return json.loads(block.group(1))


def _animations(html: str) -> list[dict]:
    block = re.search(r'<script type="application/json" id="report-animations">(.*?)</script>', html, re.DOTALL)
    return json.loads(block.group(1))


def _csv(path: Path) -> dict[str, np.ndarray]:
    header = path.read_text().split("\n", 1)[0].split(",")
    values = np.loadtxt(path, delimiter=",", skiprows=1)
    return {name: values[:, i] for i, name in enumerate(header)}


def _sig6(a) -> np.ndarray:
    return np.array([float(f"{v:.6g}") for v in np.asarray(a, dtype=float)])


# --- folders written by the CLI ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def section5(tmp_path_factory) -> Path:
    """The paper's Section 5 run (20 s at 1 kHz: 20,001 samples), with --report."""
    out = tmp_path_factory.mktemp("report") / "section5"
    assert main(["reproduce", "--out", str(out), "--report"]) == 0
    return out


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, section5) -> Path:
    """A small campaign (in process) of the Section 5 design and a rerun of its worst run, then its report."""
    base = tmp_path_factory.mktemp("report-campaign")
    spec = base / "spec.toml"
    spec.write_text(
        "seed = 11\nruns = 10\nchunk_size = 5\nduration = 5.0\nsuccess_threshold_m = 0.0008\n"
        f"[design]\ndesign_file = {json.dumps(str(section5 / 'gains.json'))}\n"
        '[trajectory]\nkind = "circle"\n'
        "[uncertainty]\nlevels = [0.0, 0.1]\n[rates]\nvalues = [200.0, 1000.0]\n"
        "[noise]\nstd = [0.002, 0.01, 0.002, 0.01, 0.005, 0.02]\nlevels = [0.0, 2.0]\n"
    )
    out = base / "camp"
    assert main(["campaign", "--spec", str(spec), "--out", str(out), "--in-process"]) == 0
    worst = _worst_run(out)
    assert main(["campaign", "rerun", str(out), "--run", str(worst)]) == 0
    assert main(["report", str(out)]) == 0
    return out


def _parquet_rows(out: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    tables = [pq.read_table(f).to_pydict() for f in sorted((out / "runs").glob("*.parquet"))]
    return {k: np.concatenate([np.asarray(t[k]) for t in tables]) for k in tables[0]}


def _worst_run(out: Path) -> int:
    rows = _parquet_rows(out)
    return int(rows["run"][np.argmax(np.nan_to_num(rows["final_position_error_m"], nan=np.inf))])


# --- decimation ----------------------------------------------------------------------------------------------------


def test_minmax_decimation_keeps_every_peak_and_both_ends(rng):
    n = 20_001
    t = np.linspace(0, 20, n)
    y = np.sin(t) + 0.01 * rng.standard_normal(n)
    spikes = rng.choice(n, 5, replace=False)
    y[spikes] = 5.0 + np.arange(5)  # isolated one-sample spikes: a stride would step over them
    y[rng.choice(n, 3, replace=False)] = -7.0
    keep = minmax_indices(y, max_points=2000)
    assert len(keep) <= 2000 and np.all(np.diff(keep) > 0)
    assert keep[0] == 0 and keep[-1] == n - 1
    assert set(spikes) <= set(keep)
    assert y[keep].max() == y.max() and y[keep].min() == y.min()
    # every bucket's extremes survive: the decimated envelope is the true one over any window of 1 % of the run
    for start in range(0, n - 200, 2000):
        window = slice(start, start + 200)
        inside = keep[(keep >= start) & (keep < start + 200)]
        assert y[inside].max() >= y[window].max() - 0.1 and y[inside].min() <= y[window].min() + 0.1


def test_minmax_decimation_of_a_path_and_of_short_signals():
    s = np.linspace(0, 2 * np.pi, 50_001)
    x, y = 2 * np.cos(s), 2 * np.sin(s)
    keep = minmax_indices(x, y, max_points=2000)
    assert len(keep) <= 2000
    # the four extreme points of the circle are kept exactly
    for a in (x, y):
        assert a[keep].max() == a.max() and a[keep].min() == a.min()
    np.testing.assert_array_equal(minmax_indices(np.arange(10.0)), np.arange(10))
    with pytest.raises(ValueError, match="max_points"):
        minmax_indices(x, y, max_points=4)


# --- the Section 5 run ---------------------------------------------------------------------------------------------


def test_section5_report_is_one_offline_file_under_10_mb(section5):
    html = (section5 / "report.html").read_text(encoding="utf-8")
    size = len(html.encode())
    print(f"Section 5 report: {size / 1e6:.2f} MB")
    assert size < 10_000_000
    assert not URL.search(html), URL.search(html) and html[URL.search(html).start() - 80 : URL.search(html).end() + 80]
    # nothing refers to another file: outside the scripts, every src or href is a data: URI or an anchor
    markup = re.sub(r"<script\b.*?</script>", "", html, flags=re.DOTALL)
    assert all(src.startswith("data:") for src in re.findall(r'\bsrc="([^"]*)"', markup))
    assert all(ref.startswith(("#", "data:")) for ref in re.findall(r'\bhref="([^"]*)"', markup))
    assert "<link" not in markup and "@import" not in markup and "<iframe" not in markup
    assert "Plotly" in html and "plotly.js v" in html  # the library itself is inside


def test_section5_report_shows_design_certificate_and_robot(section5):
    html = (section5 / "report.html").read_text(encoding="utf-8")
    gains = json.loads((section5 / "gains.json").read_text())
    assert gains["certificate"]["passed"] and ">certified<" in html and "NOT certified" not in html
    for key in ("min_eig_X", "max_eig_stability_lmi", "max_eig_region_lmi", "max_sampled_lyapunov"):
        value = gains["certificate"][key]
        shown = f"{value:.4g}".replace("-", "−")
        assert re.search(rf"<td>{key}</td><td>{re.escape(shown)}</td>", html), key
    assert "(44)" in html and "(45)" in html
    for name, value in gains["params"].items():  # Table 1, every parameter with its meaning
        assert re.search(rf"<td>{name}</td><td>{re.escape(f'{value:.4g}')}</td><td>[^<]+\[", html), name
    metrics = json.loads((section5 / "metrics.json").read_text())
    assert f"{metrics['final_position_error_m'] * 1e3:.4g} mm" in html


def test_section5_plots_are_the_papers_figures_decimated_from_the_csv(section5):
    html = (section5 / "report.html").read_text(encoding="utf-8")
    cols = _csv(section5 / "trajectory.csv")
    figs = {f["layout"]["title"]["text"].split(":")[0]: f for f in _figures(html)}
    assert set(figs) == {"Fig. 3", "Fig. 4", "Fig. 5"}
    assert figs["Fig. 3"]["layout"]["xaxis"]["title"]["text"] == "x [m]"
    assert figs["Fig. 3"]["layout"]["yaxis"]["scaleanchor"] == "x"  # equal axes, as a path must be drawn
    assert "±12 V" in figs["Fig. 5"]["layout"]["title"]["text"]
    for fig in figs.values():
        for trace in fig["data"]:
            assert len(trace["x"]) <= 2000
    robot = next(tr for tr in figs["Fig. 3"]["data"] if tr["name"] == "robot")
    xs, ys = _sig6(cols["x"]), _sig6(cols["y"])
    assert set(robot["x"]) <= set(xs) and set(robot["y"]) <= set(ys)  # samples of the run, not made up
    assert (robot["x"][0], robot["y"][0]) == (xs[0], ys[0]) and (robot["x"][-1], robot["y"][-1]) == (xs[-1], ys[-1])
    applied = [tr for tr in figs["Fig. 5"]["data"] if tr["name"] == "applied u"]
    assert len(applied) == 4
    for j, trace in enumerate(applied):
        # the extremes survive decimation: the robot starts 2 m off, every wheel saturates at +-12 V (Fig. 5)
        assert max(trace["y"]) == _sig6([cols[f"u{j}"].max()])[0]
        assert min(trace["y"]) == _sig6([cols[f"u{j}"].min()])[0]
        assert max(abs(v) for v in trace["y"]) == 12.0
    e1 = figs["Fig. 4"]["data"][0]
    assert e1["y"][0] == 2.0  # e1 = x_r - x = 2 m at t = 0: the robot starts at the centre of the circle
    (anim,) = _animations(html)
    assert anim["d"] == json.loads((section5 / "gains.json").read_text())["params"]["d"]
    assert len(anim["t"]) <= 1000 and anim["t"][0] == 0.0 and anim["t"][-1] == 20.0
    assert np.all(np.diff(anim["t"]) > 0)


def test_section5_figures_of_the_folder_are_embedded_once_each(section5):
    html = (section5 / "report.html").read_text(encoding="utf-8")
    stems = {p.stem for p in section5.glob("*.png")} | {p.stem for p in section5.glob("*.svg")}
    assert stems == {"fig2_polytopes", "fig3_paths", "fig4_errors", "fig5_inputs"}
    assert html.count('<figure class="file-figure"') == len(stems)
    for stem in stems:
        assert f"<figcaption>{stem}.svg (also {stem}.png)</figcaption>" in html
    ids = re.findall(r'\bid="([^"]+)"', re.sub(r"<script\b.*?</script>", "", html, flags=re.DOTALL))
    assert len(ids) == len(set(ids))  # no two elements of the page share an id


_HOVER_AND_ZOOM = """(async () => {
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const plot = document.getElementById("plot-1"), drag = plot.querySelector(".nsewdrag");
  plot.scrollIntoView();
  await sleep(100);
  const r = drag.getBoundingClientRect(), at = (x, y) => ({bubbles: true, clientX: r.left + x, clientY: r.top + y});
  let hover = 0;  // the most hover-label elements seen on a sweep across the middle (the path crosses it twice)
  for (let i = 0; i < 40; i++) {
    drag.dispatchEvent(new MouseEvent("mousemove", at(r.width * (0.02 + 0.024 * i), r.height / 2)));
    await sleep(30);
    hover = Math.max(hover, plot.querySelectorAll(".hoverlayer *").length);
  }
  const before = plot.layout.xaxis.range.slice();
  drag.dispatchEvent(new MouseEvent("mousedown", at(r.width * 0.3, r.height * 0.3)));
  document.dispatchEvent(new MouseEvent("mousemove", at(r.width * 0.5, r.height * 0.5)));
  document.dispatchEvent(new MouseEvent("mouseup", at(r.width * 0.5, r.height * 0.5)));
  await sleep(300);
  const buttons = plot.querySelectorAll(".modebar-btn").length;
  return JSON.stringify({hover, buttons, before, after: plot.layout.xaxis.range});
})()"""


@needs_chromium
def test_section5_report_renders_in_chromium(section5):
    scrub_to_the_end = (
        "(() => { const s = document.querySelector('.anim input[type=range]'); s.value = s.max; "
        "s.dispatchEvent(new Event('input')); return document.querySelector('.anim output').textContent; "
        "})()"
    )
    # one browser for the render, the controls and axe-core (each launch of Chromium costs seconds)
    seen = check_in_browser(
        section5 / "report.html",
        width=1280,
        height=1400,
        pdf=True,
        evaluate=[axe_script(), scrub_to_the_end, _HOVER_AND_ZOOM],  # axe on the page as it opens
        timeout=120,
    )
    print(
        f"chromium, Section 5 report: first paint {seen.paint_ms:.0f} ms, load {seen.load_ms:.0f} ms, plotly.js "
        f"run {seen.script_ms:.0f} ms, every plot drawn {seen.ready_ms:.0f} ms; "
        f"main thread {seen.main_thread_s:.2f} CPU s, "
        f"all processes {seen.cpu_s:.2f} CPU s"
    )
    assert seen.errors == ()
    assert seen.requests == ()
    assert seen.ready
    axe, *evaluated = seen.evaluated
    assert serious(axe) == []  # axe-core finds nothing serious
    assert seen.plots == 3 and seen.plot_svgs >= 3  # Figs. 3, 4, 5 drawn by Plotly
    assert seen.canvases == 1 and seen.animation_text.startswith("t = 0.00 s, position error 2.00 m")
    # the slider scrubs the run: at its end the robot is the final tracking error of metrics.json off its reference
    metrics = json.loads((section5 / "metrics.json").read_text())
    final_mm = metrics["final_reference_tracking_error_m"] * 1e3
    assert evaluated[0] == (
        f"t = 20.00 s, position error {final_mm:#.3g} mm, heading "
        f"{_csv(section5 / 'trajectory.csv')['theta'][-1]:.3f} rad"
    )
    # Fig. 3 under the policy (no inline style, no eval): the hover label shows, a drag zooms into the path
    hover = json.loads(evaluated[1])
    assert hover["hover"] > 0 and hover["buttons"] >= 5
    width = [b - a for a, b in (hover["before"], hover["after"])]
    assert 0 < width[1] < width[0] / 2  # a drag over a fifth of the plot's width
    assert seen.pixel_std > 10  # not a blank page
    assert seen.background == "rgb(255, 255, 255)"
    assert seen.ready_ms < 60_000  # a sanity bound only; the measured numbers are printed above
    # printable: the controls go, the pages come (design, robot, three figures, animation, tables, figures)
    assert "nav" in seen.print_hides and "div.controls" in seen.print_hides
    assert seen.pdf.startswith(b"%PDF") and len(re.findall(rb"/Type\s*/Page\b", seen.pdf)) >= 5


# --- --report on simulate, and a folder without a design file ------------------------------------------------------


def test_simulate_with_report_shows_the_design_it_used_while_unchanged(section5, tmp_path, capsys):
    design = tmp_path / "gains.json"
    design.write_bytes((section5 / "gains.json").read_bytes())
    out = tmp_path / "sim"
    assert main(["simulate", "--design", str(design), "--duration", "2", "--out", str(out), "--report"]) == 0
    assert "report written to" in capsys.readouterr().out
    html = (out / "report.html").read_text(encoding="utf-8")
    assert not URL.search(html)
    # the design is outside the folder: found through the manifest, shown because its SHA-256 still matches
    assert f"Design ({design})" in html and "outside the folder" in html and ">certified<" in html
    assert len(_figures(html)) == 3
    (anim,) = _animations(html)
    assert anim["t"][-1] == 2.0 and len(anim["t"]) <= 1000
    # edited afterwards: the report says so and shows no design
    design.write_text(design.read_text().replace('"sigma": 0.1', '"sigma": 0.2', 1))
    html = build_report(out)
    assert "Design (" not in html and "has changed since this run" in html


def test_report_errors_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    (tmp_path / "d").mkdir()
    (tmp_path / "folder").mkdir()
    assert main(["report", str(tmp_path / "folder"), "--out", str(tmp_path / "d")]) == 2
    assert "not a regular file" in capsys.readouterr().err
    (tmp_path / "results" / "report.html").mkdir(parents=True)
    assert main(["simulate", "--design", "x.json", "--out", str(tmp_path / "results"), "--report"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "report.html" in err  # refused before the design file is even read
    with pytest.raises(ConfigError):
        build_report(tmp_path / "missing")


# --- a campaign ----------------------------------------------------------------------------------------------------


def test_campaign_report_worst_runs_and_success_by_factor(campaign):
    html = (campaign / "report.html").read_text(encoding="utf-8")
    rows = _parquet_rows(campaign)
    assert 0 < rows["success"].mean() < 1  # the threshold splits the runs: the bars have something to show
    order = np.argsort(-np.nan_to_num(rows["final_position_error_m"], nan=np.inf))
    commands = re.findall(r'<code class="cmd">(omnilpv campaign rerun [^<]+)</code>', html)
    expected = [
        f"omnilpv campaign rerun {shlex.quote(str(campaign.resolve()))} --run {int(rows['run'][k])}" for k in order[:10]
    ]
    assert commands == expected  # worst first, each with the command that reproduces it
    figs = {f["layout"]["title"]["text"]: f for f in _figures(html)}
    success = figs["Success rate against each factor"]
    by_rate = next(tr for tr in success["data"] if tr["xaxis"] == "x3")  # third factor: the controller rate
    for level, rate, text in zip(by_rate["x"], by_rate["y"], by_rate["text"], strict=False):
        mask = rows["rate_hz"] == float(level)
        assert rate == pytest.approx(rows["success"][mask].mean(), abs=1e-6)
        assert text == f"{int(rows['success'][mask].sum())}/{int(mask.sum())}"
    hist = next(f for t, f in figs.items() if t.startswith("Distributions over 10 runs"))
    counts = hist["data"][0]["y"][:-1]  # a step line over the bin edges: one count per bin
    assert sum(counts) == 10 and len(hist["data"][0]["x"]) == len(counts) + 1  # every run in a bin
    errors = rows["final_position_error_m"]
    # the bins span the errors exactly (to the six digits written)
    assert (hist["data"][0]["x"][0], hist["data"][0]["x"][-1]) == tuple(_sig6([errors.min(), errors.max()]))
    worst = _worst_run(campaign)
    # the rerun's figures and its metrics, found in reruns/ without a word about reruns in the report's code
    assert f"reruns/run-{worst:06d}/paths.svg" in html and f"Results (reruns/run-{worst:06d}/run.json)" in html
    assert not URL.search(html)


@needs_chromium
@pytest.mark.slow  # an end-to-end run: `make test-slow`
def test_campaign_report_renders_in_the_dark_theme(campaign):
    axe = [axe_script()] if AXE_JS.is_file() else []  # and axe-core, where installed: nothing serious
    seen = check_in_browser(campaign / "report.html", color_scheme="dark", width=1100, height=1200, evaluate=axe)
    assert seen.errors == () and seen.requests == () and seen.ready
    assert [serious(found) for found in seen.evaluated] in ([], [[]])
    assert seen.plots == 2
    assert seen.background == "rgb(13, 17, 23)"  # the dark palette of the page
    assert seen.pixel_std > 10


# --- any folder: the kinds of file, not the command that wrote them -------------------------------------------------


def test_a_folder_of_any_command_gets_sections_from_its_files(tmp_path):
    """A folder as a later command (validation, fault study) might write it: JSON, CSV tables, series, figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (tmp_path / "summary.json").write_text(
        json.dumps({"max_deviation_m": 0.0123, "passed": True, "cases": [{"name": "a", "error_m": 1e-4}]})
    )
    (tmp_path / "table.csv").write_text("case,error_m,note\nnominal,0.001,ok\nfaulty,0.25,wheel 2\n")
    (tmp_path / "table.md").write_text("| case | error_m |\n|---|---|\n")
    t = np.linspace(0, 10, 5001)
    series = np.column_stack([t, np.sin(t), np.where(t > 5, 3.0, 0.0)])
    np.savetxt(tmp_path / "signals.csv", series, delimiter=",", header="t,wheel_speed_rad_s,fault", comments="")
    (tmp_path / "notes.md").write_text("# Notes\nA <b>bold</b> claim, see https://example.org/x.\n")
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    fig.savefig(tmp_path / "check.png")
    fig.savefig(tmp_path / "check.svg")
    plt.close(fig)
    (tmp_path / "robot_identified.toml").write_text("Kt = 0.026\n")
    # an excitation log: a path with voltages but no reference, so not the paper's Figs. 3 and 5
    s = np.linspace(0, 2, 201)
    log = np.column_stack([s, np.sin(s), np.cos(s), 0.1 * s, *(np.full_like(s, v) for v in (1.0, -1.0, 2.0, -2.0))])
    np.savetxt(tmp_path / "excitation_log.csv", log, delimiter=",", header="t,x,y,theta,u0,u1,u2,u3", comments="")
    (tmp_path / "evil.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"><script>alert(1)</script></svg>')
    path = write_report(tmp_path)
    html = path.read_text(encoding="utf-8")
    assert "Results (summary.json)" in html and "max deviation [m]" in html and "error [m]" in html
    assert "Table (table.csv)" in html and "<td>wheel 2</td>" in html
    assert "Notes (table.md)" not in html  # the Markdown twin of a CSV is not shown twice
    assert "Notes (notes.md)" in html and "&lt;b&gt;bold&lt;/b&gt;" in html  # text, escaped, never markup
    assert "see https:&#47;&#47;example.org/x." in html  # a URL in the folder's text is shown, not linked
    (series_fig,) = [f for f in _figures(html) if f["layout"]["title"]["text"] == "signals.csv"]
    step = next(tr for tr in series_fig["data"] if tr["name"] == "fault")
    assert len(step["x"]) <= 2000 and max(step["y"]) == 3.0 and min(step["y"]) == 0.0
    assert "check.svg (also check.png)" in html
    assert "Text (robot_identified.toml)" in html and "Kt = 0.026" in html
    titles = [f["layout"]["title"]["text"] for f in _figures(html)]
    assert "Path of the robot" in titles and "Motor voltages" in titles and not any("Fig." in t for t in titles)
    (anim,) = _animations(html)
    assert anim["t"][-1] == 2.0 and "xr" not in anim  # no reference: the robot alone
    assert "alert(1)" not in html and "<script>alert" not in html  # an SVG is an image (base64), never inlined
    assert not URL.search(html)


def test_figures_of_the_folder_are_images_of_the_files_bytes(section5):
    """An SVG is shown as ``<img>`` (it runs no script, loads nothing), its bytes exactly, with a text alternative."""
    import base64

    html = (section5 / "report.html").read_text(encoding="utf-8")
    images = dict(re.findall(r'<img alt="([^"]+)" src="data:image/svg\+xml;base64,([^"]+)">', html))
    assert "<svg" not in re.sub(r"<script\b.*?</script>", "", html, flags=re.DOTALL)  # none inline
    for stem in ("fig2_polytopes", "fig3_paths", "fig4_errors", "fig5_inputs"):
        payload = images[f"figure {stem} of the folder ({stem}.svg)"]
        assert base64.b64decode(payload) == (section5 / f"{stem}.svg").read_bytes()


def test_section5_and_campaign_reports_are_valid_html(section5, campaign):
    assert vnu_errors(section5 / "report.html", campaign / "report.html") == []


# --- the saturation study (30 s of designs: `make test-slow`) -------------------------------------------------------


@pytest.mark.slow
def test_saturation_study_report(tmp_path):
    out = tmp_path / "sat"
    assert main(["saturation-study", "--out", str(out), "--boundary-runs", "3", "--report"]) == 0
    html = (out / "report.html").read_text(encoding="utf-8")
    for name in ("designs", "governor", "tradeoff"):
        assert f"Table ({name}.csv)" in html
    assert "Results (boundary.json)" in html and "tradeoff.svg" in html and not URL.search(html)
    if CHROMIUM is not None:
        seen = check_in_browser(out / "report.html")
        assert seen.errors == () and seen.requests == () and seen.ready and seen.pixel_std > 10


@needs_chromium
def test_report_check_from_the_command_line(tmp_path, capsys):
    """``--check``: a folder of results only (no trajectory: no plotly.js, a small page), checked in Chromium."""
    (tmp_path / "summary.json").write_text(json.dumps({"final_position_error_m": 0.0017, "passed": True}))
    assert main(["report", str(tmp_path), "--check"]) == 0
    out = capsys.readouterr().out
    assert "0 console errors, 0 requests outside the file" in out
    size = (tmp_path / "report.html").stat().st_size
    assert size < 100_000 and "plotly.js v" not in (tmp_path / "report.html").read_text()
