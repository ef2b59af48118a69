"""The report of a hostile results folder runs nothing the folder holds, and says what it left out.

One folder holds every attack at once: SVG figures with event handlers, scripts,
``javascript:`` links and ``foreignObject``; CSV column names and JSON keys and values
that try to close or re-open the page's script blocks (``</script>``, ``<!--``,
``<script``, U+2028); design files that claim to be certified (edited gains with the
checksum rebuilt, edited gains without, a bare claim); symbolic links out of the folder;
JSON nested 100,000 levels deep; numbers beyond a double's range; a named pipe. Every
payload, if it ever ran, would log ``PWNED``, retitle the page and set a global; the
page is opened in headless Chromium and none of that may happen, while every plot and
every figure is drawn. The HTML is checked by the Nu HTML checker and axe-core where
they are installed (CI installs both: ``.ci/run``).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from omnilpv.cli import main
from omnilpv.report import build_report, write_report
from omnilpv.report.browser import check_in_browser, find_chromium
from omnilpv.report.html import json_for_script

CHROMIUM = find_chromium()
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None,
    reason="chromium is not installed (CI installs Debian's chromium; locally: apt-get install chromium)",
)
# the checkers, as .ci/run installs them from npm (or where OMNILPV_VNU_JAR / OMNILPV_AXE_JS say)
_NODE = Path(__file__).resolve().parent.parent / ".venv" / "node" / "node_modules"
VNU_JAR = Path(os.environ.get("OMNILPV_VNU_JAR", _NODE / "vnu-jar" / "build" / "dist" / "vnu.jar"))
AXE_JS = Path(os.environ.get("OMNILPV_AXE_JS", _NODE / "axe-core" / "axe.min.js"))
JAVA = shutil.which("java")
INSTALL = "npm install --prefix .venv/node vnu-jar axe-core (as .ci/run does)"

PAYLOAD = "console.log('PWNED');document.title='PWNED';window.__pwned=(window.__pwned||0)+1;fetch('pwned')"
TITLE = "attack folder"
# names that try to end the script block, open a comment that swallows the next one, or break a JS literal
HOSTILE_NAMES = (
    f"</script><script>{PAYLOAD}</script>",
    f"<!--<script>{PAYLOAD}",
    "line\u2028separator\u2029paragraph",
    f'<b onmouseover="{PAYLOAD}">bold</b>',
    f'<a href="javascript:{PAYLOAD}">link</a>',
    "control\x01character",
)
SVGS = {
    "svg_onload.svg": f'<svg xmlns="http://www.w3.org/2000/svg" width="120" height="80" onload="{PAYLOAD}">'
    '<rect width="120" height="80" fill="#36c"/></svg>',
    "svg_script.svg": '<svg xmlns="http://www.w3.org/2000/svg" width="120" height="80">'
    f'<script type="text/javascript">{PAYLOAD}</script><circle cx="60" cy="40" r="30" fill="#c63"/></svg>',
    "svg_xlink.svg": '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" '
    f'width="120" height="80"><a xlink:href="javascript:{PAYLOAD}"><rect width="120" height="80" fill="#3c6"/>'
    f'</a><set attributeName="onmouseover" to="{PAYLOAD}"/><animate onbegin="{PAYLOAD}" attributeName="x" '
    'dur="1s"/></svg>',
    "svg_foreign.svg": '<svg xmlns="http://www.w3.org/2000/svg" width="120" height="80"><foreignObject width="120" '
    'height="80"><body xmlns="http://www.w3.org/1999/xhtml"><img src="x" onerror="' + PAYLOAD + '"/>'
    f"<script>{PAYLOAD}</script></body></foreignObject><rect width="
    '"40" height="40" fill="#999"/></svg>',
}
# not XML, so no image: but HTML's parser reads its "/onload" as an attribute (the page inlined SVG files once)
NOT_XML_SVG = f'<svg/onload="{PAYLOAD}" width="120" height="80"><rect width="120" height="80"/></svg>'


def _checksum(doc: dict) -> str:
    """The design file's checksum, rebuilt as an attacker would: SHA-256 of its defining fields, sorted."""
    keys = ("params", "sigma", "X", "theta_box", "regions", "saturation", "uncertainty", "virtual_actuators")
    numbers = {k: doc[k] for k in keys + ("lyapunov",) if k in doc and doc[k] is not None}
    return hashlib.sha256(json.dumps(numbers, sort_keys=True).encode()).hexdigest()


def _write_csv(path: Path, header: list[str], rows: np.ndarray) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows.tolist())


@pytest.fixture(scope="module")
def attack(tmp_path_factory, paper_design) -> Path:
    """A folder holding every attack, its report written (one build shared by the tests)."""
    base = tmp_path_factory.mktemp("attack")
    outside = base / "outside"
    outside.mkdir()
    (outside / "secret.json").write_text(json.dumps({"secret": "SECRET-OUTSIDE-THE-FOLDER"}))
    (outside / "figure.svg").write_text(SVGS["svg_onload.svg"])
    folder = base / "folder"
    folder.mkdir()
    for name, text in SVGS.items():
        (folder / name).write_text(text, encoding="utf-8")
    (folder / "svg_slash.svg").write_text(NOT_XML_SVG, encoding="utf-8")
    t = np.linspace(0.0, 4.0, 401)
    # a time series whose columns are all hostile names, one with values at the edge of a double's range
    values = np.column_stack([t] + [np.sin(t + k) for k in range(len(HOSTILE_NAMES) - 1)] + [1e308 * np.cos(t)])
    _write_csv(folder / "hostile_columns.csv", ["t", *HOSTILE_NAMES], values)
    # a trajectory with a hostile extra column: Figs. 3-5 and the animation are drawn from it
    s = 2 * np.pi * t / 4.0
    traj = np.column_stack([t, np.cos(s), np.sin(s), s, *(6 * np.sin(s + k) for k in range(4)), t])
    _write_csv(folder / "trajectory.csv", ["t", "x", "y", "theta", "u0", "u1", "u2", "u3", HOSTILE_NAMES[0]], traj)
    (folder / "hostile.json").write_text(
        json.dumps({name: f"{name} {PAYLOAD}" for name in HOSTILE_NAMES} | {"lone": "\ud800"}), encoding="utf-8"
    )
    (folder / f"<img src=x onerror={PAYLOAD.split(';')[0]}>.md").write_text(f"<script>{PAYLOAD}</script>\n")
    # designs that claim to be certified: K = 0 in one region (its closed loop has the open loop's
    # integrators, eigenvalue 0 > -sigma) with the checksum rebuilt; the same without rebuilding it; a bare claim
    doc = paper_design.to_dict()
    doc["regions"][0]["K"] = np.zeros_like(np.asarray(doc["regions"][0]["K"])).tolist()
    assert doc["certificate"]["passed"] is True
    (folder / "edited_gains.json").write_text(json.dumps(doc))
    doc["sha256"] = _checksum(doc)
    (folder / "gains.json").write_text(json.dumps(doc))
    (folder / "claim.json").write_text(
        json.dumps({"format": "omnilpv.design/1", "certificate": {"passed": True, "min_eig_X": 1.0}, "sigma": 0.1})
    )
    # an ellipsoid file that says it is certified, with no design of the folder to certify it
    (folder / "certified_set.json").write_text(
        json.dumps(
            {
                "description": "certified",
                "X": np.eye(6).tolist(),
                "semi_axes": [1.0] * 6,
                "certificate": {"passed": True},
            }
        )
    )
    # links out of the folder (a file, a folder, a figure, one that points nowhere) and a named pipe
    (folder / "secret.json").symlink_to(outside / "secret.json")
    (folder / "outside_dir").symlink_to(outside, target_is_directory=True)
    (folder / "linked.svg").symlink_to(outside / "figure.svg")
    (folder / "dangling.csv").symlink_to(base / "nowhere.csv")
    os.mkfifo(folder / "pipe.csv")
    # JSON nested 100,000 levels (the parser's recursion limit) and 100 levels (parsed, too deep to show)
    (folder / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    nested: dict = {"leaf": 1}
    for _ in range(100):
        nested = {"k": nested}
    (folder / "nested.json").write_text(json.dumps(nested))
    # numbers: beyond a double (1e400, a 400-digit integer), and at its edge (shown as they are)
    (folder / "overflow.json").write_text('{"final_position_error_m": 1e400}')
    (folder / "big_int.json").write_text('{"runs_done": ' + "9" * 400 + "}")
    (folder / "edge.json").write_text('{"final_position_error_m": 1e308, "settling_time_s": -1.7976931348623157e308}')
    write_report(folder, title=TITLE)
    return folder


def _html(folder: Path) -> str:
    return (folder / "report.html").read_text(encoding="utf-8")


def _blocks(html: str) -> list[tuple[str, str]]:
    return re.findall(r"<script\b([^>]*)>(.*?)</script>", html, flags=re.DOTALL)


def _figures(html: str) -> list[dict]:
    (block,) = [body for attrs, body in _blocks(html) if 'id="report-figures"' in attrs]
    return json.loads(block)


# --- the HTML itself (no browser) ----------------------------------------------------------------------------------


def test_script_blocks_hold_only_the_pages_own_scripts_and_data(attack):
    html = _html(attack)
    blocks = _blocks(html)
    # exactly the page's blocks: figures, animations, plotly.js (as text), the page's script; none from the folder
    assert [attrs.strip() for attrs, _ in blocks] == [
        'type="application/json" id="report-figures"',
        'type="application/json" id="report-animations"',
        'type="text/plain" id="plotly-js"',
        "",
    ]
    for _, body in blocks:
        assert "<!--" not in body and not re.search(r"<script|</script", body, re.IGNORECASE)
        assert "\u2028" not in body and "\u2029" not in body
    json.loads(blocks[1][1])  # the data blocks are whole JSON
    # the data survive: the column names come back exactly (as plotly.js text: its markup escaped)
    names = {trace["name"] for fig in _figures(html) for trace in fig["data"]}
    import html as html_module

    assert {html_module.unescape(n) for n in names} >= set(HOSTILE_NAMES)
    assert not re.search(r"<(img|b|a)\b[^>]*(onerror|onmouseover|javascript:)", html, re.IGNORECASE)


def test_json_for_script_escapes_every_way_out_of_a_script_block():
    hostile = {"</script><!--<script>": ["\u2028\u2029", "a&b>c", "http://x"], "é": 1.5}
    text = json_for_script(hostile)
    assert json.loads(text) == hostile  # the same data
    assert re.fullmatch(r"[ -~]*", text)  # ASCII only: U+2028 and U+2029 escaped too
    assert not re.search(r"[<>&]|://", text)
    with pytest.raises(ValueError):
        json_for_script({"x": math.inf})


def test_policy_runs_only_the_pages_scripts_by_hash(attack):
    html = _html(attack)
    (policy,) = re.findall(r'http-equiv="Content-Security-Policy" content="([^"]+)"', html)
    policy = policy.replace("&#x27;", "'")
    directives = dict(d.strip().split(" ", 1) for d in policy.split(";"))
    assert directives["default-src"] == "'none'"
    assert "unsafe-inline" not in policy and "unsafe-eval" not in policy
    scripts = [body for attrs, body in _blocks(html) if attrs.strip() in ("", 'type="text/plain" id="plotly-js"')]
    import base64

    allowed = set(directives["script-src"].split())
    for body in scripts:  # the page's script, and plotly.js (run from its text): each allowed by its hash
        assert f"'sha256-{base64.b64encode(hashlib.sha256(body.encode()).digest()).decode()}'" in allowed
    assert len(allowed) == len(scripts)


def test_designs_are_shown_as_loading_them_concludes(attack):
    html = _html(attack)
    reasons = {
        "gains.json": "its certificate failed",  # checksum rebuilt: the certificate, computed again, fails
        "edited_gains.json": "the numbers do not match the checksum",
        "claim.json": "lacks the field",
    }
    for name, reason in reasons.items():
        section = re.search(rf'<section id="design-\d+"><h2>Design \({re.escape(name)}\)</h2>(.*?)</section>', html)
        assert section, name
        body = section.group(1)
        assert 'badge bad">refused' in body and ">certified<" not in body, name
        assert f"Loading the file refused it: design file &#x27;{attack / name}&#x27;: " in body
        assert reason in body and "Certificate margins" not in body, name
    glance = re.search(r'<div class="glance">(.*?)</div></header>', html, re.DOTALL).group(1)
    assert ">certified<" not in glance and glance.count(">refused<") == 3
    # the robot's parameters are not taken from a refused design
    assert '<section id="robot">' not in html
    # nor is an ellipsoid called certified because its file says so
    assert "Certified set (" not in html
    ellipsoid = re.search(r"<h2>Ellipsoid \(certified_set.json\)</h2>(.*?)</section>", html).group(1)
    assert 'badge bad">not certified' in ellipsoid and "passed" not in ellipsoid


def test_links_pipes_deep_json_and_huge_numbers_get_one_line_each(attack):
    html = _html(attack)
    assert "SECRET-OUTSIDE" not in html  # nothing read through a link
    left = dict(re.findall(r"<li><code>([^<]+)</code>: ([^<]+)</li>", html))
    outside = str(attack.parent / "outside")
    for name in ("secret.json", "outside_dir", "linked.svg"):
        assert left[name].startswith("symbolic link to ") and "(outside the folder): not followed" in left[name]
        assert outside in left[name].replace("&#x27;", "'") or "outside" in left[name]
    assert "not followed" in left["dangling.csv"]
    assert left["pipe.csv"] == "a named pipe, not a file: not read"
    assert left["deep.json"] == left["nested.json"] == "not shown: nested deeper than 64 levels"
    assert left["overflow.json"] == "not shown: it holds a number beyond the range of a double (1e400)"
    assert left["big_int.json"] == "not shown: it holds an integer beyond the range of a double (400 digits)"
    # at a double's edge: shown as the number it is (1e308 m is beyond millimetres: shown in metres)
    assert "1.000·10<sup>308</sup> m" in html and "−1.798·10<sup>308</sup>" in html


def test_cli_report_of_the_folder_is_exit_0_and_of_a_link_to_nothing_exit_2(attack, tmp_path, capsys):
    out = tmp_path / "again.html"
    assert main(["report", str(attack), "--out", str(out), "--title", TITLE]) == 0
    assert "report written to" in capsys.readouterr().out
    assert main(["report", str(attack / "dangling.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "dangling.csv" in err and "is not a folder" in err
    # the same folder gives the same page, but for the time it was made
    strip = re.compile(r"made \d{4}-\d\d-\d\d \d\d:\d\d UTC")
    assert strip.sub("", out.read_text(encoding="utf-8")) == strip.sub("", build_report(attack, title=TITLE))


# --- in the browser ------------------------------------------------------------------------------------------------

_PROBE = """(() => JSON.stringify({
  title: document.title,
  pwned: window.__pwned === undefined ? null : window.__pwned,
  images: [...document.images].map(i => [i.alt, i.complete && i.naturalWidth > 0]),
  handlers: [...document.querySelectorAll("*")].filter(e => [...e.attributes].some(a => /^on/i.test(a.name)))
    .map(e => e.tagName),
  foreign: document.querySelectorAll("foreignObject, iframe, object, embed").length,
  jsLinks: [...document.querySelectorAll("a[href], [*|href]")].filter(e => /javascript:/i.test(
    e.getAttribute("href") || e.getAttribute("xlink:href") || "")).length,
  running: [...document.scripts].filter(s => !s.type).length,
  legends: [...document.querySelectorAll(".legendtext")].map(e => e.textContent),
}))()"""


# hover over and click everything a payload could wait on
_POKE = (
    "(() => { for (const e of document.querySelectorAll('main img, main td, main pre, .legendtext')) {"
    " for (const t of ['mouseover', 'click']) e.dispatchEvent(new MouseEvent(t, {bubbles: true})); }"
    " return new Promise(r => setTimeout(() => r(1), 300)); })()"
)


@pytest.fixture(scope="module")
def seen(attack):
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (CI installs Debian's chromium; locally: apt-get install chromium)")
    # one browser for the probe and axe-core (each launch of Chromium costs seconds); axe runs after the poke, on
    # the page as a reader left it
    axe = [axe_script()] if AXE_JS.is_file() else []
    return check_in_browser(attack / "report.html", evaluate=[_POKE, _PROBE, *axe], timeout=120)


@needs_chromium
def test_nothing_from_the_folder_runs_in_chromium(seen):
    probe = json.loads(seen.evaluated[1])
    assert not [m for m in seen.console if "PWNED" in m]
    assert probe["title"] == TITLE and probe["pwned"] is None
    assert seen.errors == ()  # no exception, and no script the policy had to refuse
    assert seen.requests == ()  # no fetch('pwned'), nothing outside the file
    assert probe["handlers"] == [] and probe["foreign"] == 0 and probe["jsLinks"] == 0
    assert probe["running"] == 2  # the page's script and plotly.js, nothing else


@needs_chromium
def test_every_plot_and_figure_is_drawn_in_chromium(attack, seen):
    probe = json.loads(seen.evaluated[1])
    # the path and the voltages of the trajectory (no reference: not Figs. 3-5), and the time series
    assert seen.ready and seen.plots == len(_figures(_html(attack))) == 3
    assert seen.canvases == 1 and seen.animation_text.startswith("t = 0.00 s")
    # every SVG of the folder drawn as an image, with its alternative text; the linked one not at all; the one
    # that is not XML is not drawn (its alternative text shows)
    drawn = dict(probe["images"])
    assert drawn == {
        f"figure {Path(n).stem} of the folder ({n})": n != "svg_slash.svg" for n in [*SVGS, "svg_slash.svg"]
    }
    # the hostile column names are shown as text in the legend, exactly
    assert set(HOSTILE_NAMES[:2]) <= set(probe["legends"])
    assert seen.pixel_std > 10


# --- validity and accessibility ------------------------------------------------------------------------------------


def vnu_errors(*paths: Path) -> list[str]:
    """The Nu HTML checker's errors for ``paths`` (one line each); skips the test when it is not installed."""
    if JAVA is None or not VNU_JAR.is_file():
        pytest.skip(f"the Nu HTML checker needs java and vnu.jar ({VNU_JAR}): {INSTALL}")
    run = subprocess.run(
        # C1 only and the serial collector: a third of the default start-up on a busy machine, same checks
        [JAVA, "-XX:TieredStopAtLevel=1", "-XX:+UseSerialGC", "-Xss8m", "-jar", str(VNU_JAR), "--errors-only"]
        + ["--format", "gnu", *map(str, paths)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = [line for line in (run.stdout + run.stderr).splitlines() if line.strip()]
    assert run.returncode in (0, 1), lines
    return lines


def axe_script() -> str:
    """An expression that runs axe-core on the page and gives its violations as JSON; skips when not installed."""
    if not AXE_JS.is_file():
        pytest.skip(f"axe-core is not installed ({AXE_JS}): {INSTALL}")
    return (
        AXE_JS.read_text(encoding="utf-8")
        + "\n;axe.run(document, {resultTypes: ['violations']}).then(r => JSON.stringify(r.violations.map(v =>"
        " [v.impact, v.id, v.help, v.nodes.map(n => n.target.join(' '))])))"
    )


def serious(found: str) -> list[str]:
    """The serious and critical ones of axe-core's violations (one line each)."""
    return [
        f"{impact} {ident}: {text} ({nodes[:4]})"
        for impact, ident, text, nodes in json.loads(found)
        if impact in ("serious", "critical")
    ]


def test_the_report_of_the_attack_folder_is_valid_html(attack):
    assert vnu_errors(attack / "report.html") == []


@needs_chromium
def test_axe_finds_nothing_serious_in_the_report_of_the_attack_folder(seen):
    # after the page was poked: hovered and clicked as a reader would
    axe_script()  # skips when axe-core is not installed
    assert serious(seen.evaluated[2]) == []


def test_a_folder_of_many_design_files_gets_eight_checked(tmp_path):
    """Each design is certified again (about a second each): a folder of many is not a way to stall the report."""
    claim = {"format": "omnilpv.design/1", "certificate": {"passed": True}}
    for i in range(9):
        (tmp_path / f"design_{i}.json").write_text(json.dumps(claim))
    html = build_report(tmp_path)
    assert html.count("<p>Loading the file refused it: design file ") == 8
    assert html.count('badge bad">not checked') == 2  # the ninth file, in its section and at a glance
    assert "Not checked: a report certifies its first 8 design files only." in html


def test_a_folder_of_many_files_gives_a_page_of_bounded_size(tmp_path):
    """3,000 results files: 200 sections and the files' list, the first 2,000 files listed, the rest counted."""
    for i in range(3000):
        (tmp_path / f"r{i:04d}.json").write_text(json.dumps({"final_position_error_m": 1e-3, "i": i}))
    html = build_report(tmp_path)
    assert html.count("<section id=") == 200 + 1
    assert html.count("not shown: a report has at most 200 sections") == 2000 - 200  # in the list
    assert "1,000 more files not listed" in html
    assert len(html.encode()) < 3_000_000
