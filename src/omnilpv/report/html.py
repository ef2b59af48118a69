"""HTML pieces of a report: escaped text, tables of numbers with units, embedded figures, the page.
Everything a report shows is inside its one file: figures as ``data:`` URIs in ``<img>``
(an SVG shown as an image runs no script), the Plotly library inline, the data as JSON
in ``<script type="application/json">`` blocks. Nothing refers to another file or to the
network, and the page's policy lets only its own scripts run (by their SHA-256).
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import math
import re
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = [
    "esc",
    "fmt",
    "label",
    "table",
    "value_html",
    "figure_html",
    "image_html",
    "json_for_script",
    "script_json",
    "safe_script",
    "page",
]

# unit suffixes of the names omnilpv writes (final_position_error_m, rate_hz, ...)
_UNITS = (
    ("_V2s", "V²·s"),
    ("_m_s", "m/s"),
    ("_rad_s", "rad/s"),
    ("_hz", "Hz"),
    ("_Hz", "Hz"),
    ("_rad", "rad"),
    ("_V", "V"),
    ("_m", "m"),
    ("_s", "s"),
)


# code points an HTML document may not hold (controls other than whitespace, surrogates, noncharacters)
_FORBIDDEN = re.compile(
    "[\x00-\x08\x0b\x0e-\x1f\x7f-\x9f\ud800-\udfff\ufdd0-\ufdef"
    + "".join(f"{chr(plane * 0x10000 + 0xFFFE)}{chr(plane * 0x10000 + 0xFFFF)}" for plane in range(17))
    + "]"
)


def esc(text: Any) -> str:
    """Text for HTML; a URL in it is shown, never a URL in the file (``:&#47;&#47;`` reads as ``://``).

    A code point HTML forbids (a control character, a lone surrogate, a noncharacter) is shown as U+FFFD.
    """
    return _FORBIDDEN.sub("\ufffd", html.escape(str(text), quote=True)).replace("://", ":&#47;&#47;")


def fmt(value: Any) -> str:
    """A number to four significant digits (integers whole), anything else as text."""
    if isinstance(value, bool) or value is None:
        return {True: "yes", False: "no", None: "–"}[value]
    if isinstance(value, int):
        return f"{value:,}".replace(",", "\u2009")
    if isinstance(value, float):
        if not math.isfinite(value):
            return "–" if math.isnan(value) else ("∞" if value > 0 else "−∞")
        if value != 0.0 and (abs(value) < 1e-3 or abs(value) >= 1e6):
            mantissa, exponent = f"{value:.3e}".split("e")
            return f"{mantissa.replace('-', '−')}·10<sup>{int(exponent)}</sup>"
        return f"{value:.4g}".replace("-", "−")
    return esc(value)


def label(key: str) -> str:
    """``final_position_error_m`` -> ``final position error [m]``."""
    key = str(key)
    for suffix, unit in _UNITS:
        if key.endswith(suffix) and len(key) > len(suffix):
            return f"{key[: -len(suffix)].replace('_', ' ')} [{unit}]"
    return key.replace("_", " ")


def _cell(value: Any) -> str:
    if isinstance(value, float) and math.isfinite(value):
        return f'<td class="num" title="{value!r}">{fmt(value)}</td>'
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return f'<td class="num">{fmt(value)}</td>'
    return f"<td>{fmt(value)}</td>"


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]], *, caption: str = "", raw: bool = False) -> str:
    """An HTML table; numbers right-aligned to four significant digits (full value on hover).

    With ``raw=True`` the cells are trusted HTML (built here), not values.
    """
    head = "".join(f'<th scope="col">{esc(h)}</th>' for h in headers)
    body = []
    for row in rows:
        cells = "".join(f"<td>{c}</td>" if raw else _cell(c) for c in row)
        body.append(f"<tr>{cells}</tr>")
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    return f'<div class="scroll"><table>{cap}<thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table></div>'


def _scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def value_html(value: Any, *, depth: int = 0) -> str:
    """Any JSON value as HTML: scalars formatted, lists of numbers inline, matrices and records as tables."""
    if _scalar(value):
        return fmt(value)
    if isinstance(value, list):
        if not value:
            return "none"
        if all(_scalar(v) for v in value):
            if len(value) > 24:
                nums = [v for v in value if isinstance(v, (int, float)) and not isinstance(v, bool)]
                span = f", from {fmt(min(nums))} to {fmt(max(nums))}" if nums else ""
                return f"{len(value)} values{span}"
            return ", ".join(fmt(v) for v in value)
        if all(isinstance(v, list) and all(_scalar(x) for x in v) for v in value) and len(value) <= 24:
            rows = "".join("<tr>" + "".join(_cell(x) for x in row) + "</tr>" for row in value)
            return f'<table class="matrix"><tbody>{rows}</tbody></table>'
        if all(isinstance(v, dict) for v in value) and depth < 3:
            cols: list[str] = []
            for v in value:
                cols += [k for k in v if k not in cols]
            rows_html = [[value_html(v.get(c), depth=depth + 1) for c in cols] for v in value[:200]]
            more = f"<p class=note>first 200 of {len(value)} records</p>" if len(value) > 200 else ""
            return table([label(c) for c in cols], rows_html, raw=True) + more
        return f"{len(value)} items"
    if isinstance(value, dict):
        if not value:
            return "none"
        if depth >= 4:
            return f"{len(value)} fields"
        return dict_table(value, depth=depth + 1)
    return esc(value)


def dict_table(data: dict[str, Any], *, depth: int = 0, caption: str = "") -> str:
    """A mapping as a two-column table (name with unit, value); nested mappings nest."""
    rows = [(f'<span title="{esc(k)}">{esc(label(k))}</span>', value_html(v, depth=depth)) for k, v in data.items()]
    cls = "kv" if depth == 0 else "kv nested"
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    body = "".join(f'<tr><th scope="row">{k}</th><td>{v}</td></tr>' for k, v in rows)
    return f'<div class="scroll"><table class="{cls}">{cap}<tbody>{body}</tbody></table></div>'


# --- figures -------------------------------------------------------------------------------------------------------


def image_html(payload: bytes, mime: str, alt: str) -> str:
    """A figure file as an ``<img>`` of a ``data:`` URI: an SVG shown as an image runs no script, loads nothing."""
    return f'<img alt="{esc(alt)}" src="{data_uri(payload, mime)}">'


def data_uri(payload: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(payload).decode('ascii')}"


def figure_html(caption: str, body: str, *, anchor: str = "") -> str:
    ident = f' id="{esc(anchor)}"' if anchor else ""
    return f'<figure class="file-figure"{ident}>{body}<figcaption>{esc(caption)}</figcaption></figure>'


# --- scripts -------------------------------------------------------------------------------------------------------


def json_for_script(data: Any) -> str:
    """JSON that can sit inside any ``<script>`` block: the one way data enters the page's scripts.

    ``<``, ``>`` and ``&`` are written as ``\\u003c``, ``\\u003e`` and ``\\u0026`` (so no ``</script``,
    ``<!--`` or ``<script`` can end or re-open the block), U+2028 and U+2029 as escapes (so the text is
    also a JavaScript literal), every other non-ASCII character as an escape, and ``://`` as
    ``:\\/\\/``. JSON reads all of these as the same characters. NaN and infinities are refused.
    """
    text = json.dumps(data, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    for raw, escaped in _SCRIPT_JSON_ESCAPES:
        text = text.replace(raw, escaped)
    return text


_SCRIPT_JSON_ESCAPES = (
    ("<", "\\u003c"),
    (">", "\\u003e"),
    ("&", "\\u0026"),
    ("\u2028", "\\u2028"),
    ("\u2029", "\\u2029"),
    ("://", ":\\/\\/"),
)


def script_json(ident: str, data: Any) -> str:
    """Data for the page's scripts, in a block the browser does not execute (:func:`json_for_script`)."""
    return f'<script type="application/json" id="{esc(ident)}">{json_for_script(data)}</script>'


_JS_CONTROL = re.compile("[\x00-\x08\x0b\x0e-\x1f\x7f-\x9f]")
_JS_MARKUP = re.compile(r"<(?=!--|/?script)", re.IGNORECASE)


def safe_script(js: str) -> str:
    """JavaScript that can sit inside ``<script>``: no URL scheme spelt out, no markup, no raw control character.

    Plotly's bundle names the XML namespaces (``http://www.w3.org/2000/svg``, needed by
    ``createElementNS``) and carries URLs of features a report never uses (map tiles,
    the plotly.com link of the mode bar, which the report turns off). In JavaScript
    string, template and regular-expression literals, ``\\/`` is ``/``, ``\\x3C`` is ``<`` and
    ``\\u0001`` is U+0001: writing ``://`` as ``:\\/\\/``, the ``<`` of ``<!--``, ``<script`` and
    ``</script`` as ``\\x3C`` and a raw control character (which HTML forbids; plotly.js has two,
    in a PNG and a PSD signature) as its escape keeps every value the same. Carriage returns
    become line feeds, as HTML's parser would make them (the script's hash is of what the
    browser sees). (Minified code has these only inside literals; the browser test would see
    the syntax error if one were not.)
    """
    js = js.replace("\r\n", "\n").replace("\r", "\n").replace("://", ":\\/\\/")
    js = _JS_CONTROL.sub(lambda m: f"\\u{ord(m.group()):04x}", js)
    return _JS_MARKUP.sub(r"\\x3C", js)


def script_hash(js: str) -> str:
    """The Content-Security-Policy source that lets exactly this script (or style sheet) text run."""
    return "'sha256-" + base64.b64encode(hashlib.sha256(js.encode("utf-8")).digest()).decode("ascii") + "'"


# plotly.js's style sheets: the one its rules go into, and those it fills once, each created only if no element of
# its id is in the page (``if(!document.getElementById("<id>")){var e=document.createElement("style")``)
_PLOTLY_SHEET = re.compile(r'getElementById\("([\w.-]+)"\)\)\{var \w+=document\.createElement\("style"\)')


def _plotly_style_ids(library: str) -> list[str]:
    return ["plotly.js-style-global", *dict.fromkeys(_PLOTLY_SHEET.findall(library))]


CSS = """
:root{color-scheme:light dark;--bg:#ffffff;--fg:#1f2328;--muted:#59636e;--card:#f6f8fa;--border:#d1d9e0;
--accent:#0969da;--ok:#1a7f37;--bad:#cf222e;--robot:#1f6feb;--ref:#d1242f;--des:#1f2328;--wheel:#8250df;
--head:#1a7f37;--grid:rgba(110,118,129,.28);--figbg:#ffffff}
@media (prefers-color-scheme:dark){:root{--bg:#0d1117;--fg:#e6edf3;--muted:#9198a1;--card:#151b23;--border:#3d444d;
--accent:#4493f8;--ok:#3fb950;--bad:#f85149;--robot:#58a6ff;--ref:#ff7b72;--des:#e6edf3;--wheel:#d2a8ff;
--head:#3fb950;--grid:rgba(145,152,161,.25);--figbg:#f0f3f6}}
*{box-sizing:border-box}
body{margin:0;background:var(--bg);color:var(--fg);font:15px/1.5 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif}
header,main,footer{max-width:1180px;margin:0 auto;padding:0 20px}
header{padding-top:18px}
h1{font-size:1.6em;margin:.3em 0}h2{font-size:1.3em;margin:1.6em 0 .5em;border-bottom:1px solid var(--border)}
h3{font-size:1.05em;margin:1.2em 0 .4em}
nav{position:sticky;top:0;z-index:5;background:var(--bg);border-bottom:1px solid var(--border);padding:6px 20px}
nav a{color:var(--accent);margin-right:14px;text-decoration:none;white-space:nowrap}
.muted,.note,figcaption{color:var(--muted)}.note{font-size:.9em}
.badge{display:inline-block;padding:1px 8px;border-radius:10px;font-weight:600;border:1px solid currentColor}
.ok{color:var(--ok)}.bad{color:var(--bad)}
.glance{display:grid;grid-template-columns:repeat(auto-fill,minmax(210px,1fr));gap:10px;margin:12px 0}
.glance div{background:var(--card);border:1px solid var(--border);border-radius:8px;padding:8px 12px}
.glance b{display:block;font-size:1.25em}
.scroll{overflow-x:auto;max-width:100%}
table{border-collapse:collapse;margin:6px 0 12px;font-variant-numeric:tabular-nums}
th,td{border:1px solid var(--border);padding:3px 8px;text-align:left;vertical-align:top}
thead th{background:var(--card)}td.num{text-align:right;white-space:nowrap}
table.kv>tbody>tr>th{background:var(--card);font-weight:500;white-space:nowrap}
table.matrix td{border-color:var(--grid);font-size:.85em}
caption{text-align:left;color:var(--muted);padding:2px 0}
.plot{width:100%;min-height:420px;border:1px solid var(--border);border-radius:8px;margin:10px 0}
figure{margin:14px 0}
.file-figure img,.file-figure svg{max-width:100%;height:auto;background:var(--figbg);border-radius:6px;display:block}
.anim{border:1px solid var(--border);border-radius:8px;padding:10px;margin:10px 0}
.anim canvas{width:100%;height:min(70vh,620px);display:block;background:var(--card);border-radius:6px}
.controls{display:flex;gap:10px;align-items:center;flex-wrap:wrap;margin-top:8px}
.controls input[type=range]{flex:1;min-width:200px}
.key span{margin-right:14px;white-space:nowrap}.key i{display:inline-block;width:18px;height:3px;vertical-align:middle;
margin-right:4px}
.k-des{background:var(--des)}.k-ref{background:var(--ref)}.k-robot{background:var(--robot)}
.k-wheel{background:var(--wheel)}.k-head{background:var(--head)}
button,select{font:inherit;color:inherit;background:var(--card);border:1px solid var(--border);border-radius:6px;
padding:2px 10px;cursor:pointer}
code,pre{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:.9em}
pre{background:var(--card);border:1px solid var(--border);border-radius:6px;padding:8px;overflow-x:auto}
code.cmd{background:var(--card);padding:1px 5px;border-radius:4px;user-select:all;white-space:nowrap}
details{margin:6px 0}summary{cursor:pointer;color:var(--accent)}
@media print{nav,.controls,.copy,.modebar-container{display:none!important}
:root{--bg:#fff;--fg:#000;--muted:#444;--card:#f4f4f4;--border:#999;--des:#000;--figbg:#fff}
body{font-size:10.5pt}header,main,footer{max-width:none;padding:0}
.plot,figure,.anim,table{break-inside:avoid}h2,h3{break-after:avoid}.anim canvas{height:12cm}}
"""

JS = r"""
(function () {
  "use strict";
  const root = document.documentElement;
  const cssVar = (name) => getComputedStyle(root).getPropertyValue(name).trim();
  let printing = false;
  const resolve = (v) => {
    if (typeof v === "string" && v.startsWith("var(")) {
      return printing && v === "var(--des)" ? "#000" : cssVar(v.slice(4, -1));
    }
    if (Array.isArray(v)) return v.map(resolve);
    if (v && typeof v === "object") {
      const out = {};
      for (const k of Object.keys(v)) out[k] = resolve(v[k]);
      return out;
    }
    return v;
  };
  function themed(layout) {
    const out = resolve(layout);
    const fg = printing ? "#000" : cssVar("--fg"), grid = printing ? "#bbb" : cssVar("--grid");
    out.paper_bgcolor = "rgba(0,0,0,0)";
    out.plot_bgcolor = "rgba(0,0,0,0)";
    out.font = Object.assign({}, out.font, {color: fg});
    for (const k of Object.keys(out)) {
      if (/^[xy]axis\d*$/.test(k)) {
        out[k] = Object.assign({}, out[k], {gridcolor: grid, zerolinecolor: grid, linecolor: grid});
      }
    }
    return out;
  }
  const config = {responsive: true, displaylogo: false, showLink: false, showSendToCloud: false,
                   modeBarButtonsToRemove: ["sendDataToCloud", "select2d", "lasso2d"]};
  const figures = JSON.parse(document.getElementById("report-figures").textContent);
  const anims = JSON.parse(document.getElementById("report-animations").textContent);
  const render = (f) => Plotly.react(f.id, resolve(f.data), themed(f.layout), config);
  let plotted = false;
  const renderAll = () => plotted ? Promise.all(figures.map(render)) : Promise.resolve();
  const animators = anims.map((a) => animation(document.getElementById(a.id), a));
  // plotly.js (4.8 MB) is run after the first paint: tables, figures and the animation show at once
  const start = () => {
    if (figures.length) {
      window.PlotlyConfig = {MathJaxConfig: "local"};
      const lib = document.createElement("script");
      lib.textContent = document.getElementById("plotly-js").textContent;  // allowed by its hash
      document.head.appendChild(lib);
      window.reportScriptMs = performance.now();
      plotted = true;
    }
    renderAll().then(() => {
      window.reportReadyMs = performance.now();
      root.dataset.ready = "true";
    });
  };
  requestAnimationFrame(() => setTimeout(start, 0));
  // a table wider than the page scrolls: reachable by keyboard then (and only then)
  const scrollable = () => document.querySelectorAll(".scroll").forEach((el) => {
    if (el.scrollWidth > el.clientWidth) el.tabIndex = 0; else el.removeAttribute("tabindex");
  });
  scrollable();
  window.addEventListener("resize", scrollable);
  const retheme = () => { renderAll(); animators.forEach((redraw) => redraw()); };
  window.matchMedia("(prefers-color-scheme: dark)").addEventListener("change", retheme);
  window.addEventListener("beforeprint", () => {
    printing = true;
    document.querySelectorAll("details").forEach((d) => { d.dataset.wasOpen = d.open; d.open = true; });
    retheme();
  });
  window.addEventListener("afterprint", () => {
    printing = false;
    document.querySelectorAll("details").forEach((d) => { d.open = d.dataset.wasOpen === "true"; });
    retheme();
  });
  document.querySelectorAll("button.copy").forEach((b) => b.addEventListener("click", () => {
    const text = b.dataset.text;
    const done = () => { b.textContent = "copied"; setTimeout(() => { b.textContent = "copy"; }, 1200); };
    if (navigator.clipboard && window.isSecureContext) {
      navigator.clipboard.writeText(text).then(done, () => select(b));
    } else { select(b); }
  }));
  function select(b) {
    const code = b.previousElementSibling, range = document.createRange();
    range.selectNodeContents(code);
    const sel = window.getSelection();
    sel.removeAllRanges();
    sel.addRange(range);
    b.textContent = "selected: Ctrl+C";
  }

  // Top view of the robot: chassis (square of half-side d), four wheels, heading, and the
  // reference model's pose as a dashed outline; the slider scrubs the time.
  function animation(el, a) {
    const canvas = el.querySelector("canvas"), slider = el.querySelector("input[type=range]");
    const play = el.querySelector("button.play"), speed = el.querySelector("select.speed");
    const follow = el.querySelector("input.follow"), readout = el.querySelector("output");
    const n = a.t.length, d = a.d;
    slider.max = String(n - 1);
    const all = (k) => [].concat(a[k], a[k + "r"] || [], a[k + "d"] || []);
    const xs = all("x"), ys = all("y"), pad = 3 * d + 0.1;
    const full = {x0: Math.min(...xs) - pad, x1: Math.max(...xs) + pad, y0: Math.min(...ys) - pad,
                  y1: Math.max(...ys) + pad};
    const wheels = [[[-0.4, 1], [0.4, 1]], [[1, -0.4], [1, 0.4]], [[-0.4, -1], [0.4, -1]], [[-1, -0.4], [-1, 0.4]]];
    let k = 0, playing = false, last = 0;
    function draw() {
      const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth, h = canvas.clientHeight;
      if (!w || !h) return;
      canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
      const g = canvas.getContext("2d");
      g.setTransform(dpr, 0, 0, dpr, 0, 0);
      g.clearRect(0, 0, w, h);
      let v = full;
      if (follow.checked) {
        const r = 12 * d;
        v = {x0: a.x[k] - r, x1: a.x[k] + r, y0: a.y[k] - r, y1: a.y[k] + r};
      }
      const s = Math.min(w / (v.x1 - v.x0), h / (v.y1 - v.y0));
      const ox = (w - s * (v.x1 - v.x0)) / 2, oy = (h - s * (v.y1 - v.y0)) / 2;
      const px = (x) => ox + s * (x - v.x0), py = (y) => h - oy - s * (y - v.y0);
      const line = (X, Y, upto, color, width, dash) => {
        g.beginPath(); g.strokeStyle = color; g.lineWidth = width; g.setLineDash(dash || []);
        for (let i = 0; i <= upto; i++) { const f = i ? "lineTo" : "moveTo"; g[f](px(X[i]), py(Y[i])); }
        g.stroke();
      };
      const color = (name) => cssVar(name);
      if (a.xd) line(a.xd, a.yd, a.xd.length - 1, color("--des"), 2);
      if (a.xr) line(a.xr, a.yr, n - 1, color("--ref"), 1.2, [6, 4]);
      line(a.x, a.y, k, color("--robot"), 1.5);
      const pose = (x, y, th, body, wheel, head, dash) => {
        const c = Math.cos(th), sn = Math.sin(th);
        const P = (u, q) => [px(x + d * (c * u - sn * q)), py(y + d * (sn * u + c * q))];
        g.setLineDash(dash || []);
        g.beginPath(); g.strokeStyle = body; g.lineWidth = 2;
        [[-1, -1], [1, -1], [1, 1], [-1, 1]].forEach((p, i) => { const q = P(p[0], p[1]); g[i ? "lineTo" : "moveTo"](q[0], q[1]); });
        g.closePath(); g.stroke();
        if (wheel) {
          g.lineWidth = Math.max(3, 0.25 * d * s); g.strokeStyle = wheel; g.setLineDash([]);
          wheels.forEach((seg) => { const p = P(...seg[0]), q = P(...seg[1]); g.beginPath(); g.moveTo(...p); g.lineTo(...q); g.stroke(); });
        }
        const o = P(0, 0), f = P(1.6, 0);
        g.beginPath(); g.strokeStyle = head; g.lineWidth = 2; g.setLineDash(dash || []); g.moveTo(...o); g.lineTo(...f); g.stroke();
      };
      if (a.xr) pose(a.xr[k], a.yr[k], a.thetar[k], color("--ref"), null, color("--ref"), [4, 3]);
      pose(a.x[k], a.y[k], a.theta[k], color("--robot"), color("--wheel"), color("--head"));
      g.setLineDash([]);
      const err = a.xr ? Math.hypot(a.xr[k] - a.x[k], a.yr[k] - a.y[k]) : NaN;
      readout.textContent = "t = " + a.t[k].toFixed(2) + " s" +
        (a.xr ? ", position error " + (err >= 1 ? err.toPrecision(3) + " m" : (1e3 * err).toPrecision(3) + " mm") : "") +
        ", heading " + a.theta[k].toFixed(3) + " rad";
    }
    slider.addEventListener("input", () => { k = +slider.value; draw(); });
    follow.addEventListener("change", draw);
    function step(now) {
      if (!playing) return;
      const dt = (now - last) / 1000 * (+speed.value);
      last = now;
      const target = a.t[k] + dt;
      while (k < n - 1 && a.t[k + 1] <= target) k++;
      if (k >= n - 1) { playing = false; play.textContent = "play"; }
      slider.value = String(k); draw();
      if (playing) requestAnimationFrame(step);
    }
    play.addEventListener("click", () => {
      playing = !playing; play.textContent = playing ? "pause" : "play";
      if (playing) { if (k >= n - 1) k = 0; last = performance.now(); requestAnimationFrame(step); }
    });
    if (window.ResizeObserver) new ResizeObserver(draw).observe(canvas);
    draw();
    return draw;
  }
})();
"""


def page(
    *,
    title: str,
    nav: Sequence[tuple[str, str]],
    body: str,
    figures: list[dict[str, Any]],
    animations: list[dict[str, Any]],
    plotly_js: str,
    generator: str,
) -> str:
    """The whole report: one HTML document with its styles, data and scripts inside.

    Its Content-Security-Policy runs only the page's own script and plotly.js, and applies
    only the page's own style sheet, each by its SHA-256 (no ``'unsafe-inline'``, no
    ``'unsafe-eval'``); nothing is loaded from outside the file. plotly.js adds its rules to
    style sheets it finds by id, or else creates: they are in the page from the start, empty
    (allowed by the hash of the empty text), so it creates none.
    """
    links = "".join(f'<a href="#{esc(a)}">{esc(t)}</a>' for a, t in nav)
    library = safe_script(plotly_js) if figures else ""
    scripts = " ".join(script_hash(js) for js in ((JS, library) if library else (JS,)))
    sheets = _plotly_style_ids(library) if library else []
    styles = " ".join(script_hash(css) for css in ((CSS, "") if sheets else (CSS,)))
    policy = (
        f"default-src 'none'; script-src {scripts}; style-src {styles}; img-src data: blob:; "
        "font-src data:; connect-src 'none'; base-uri 'none'; form-action 'none'"
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        '<meta name="color-scheme" content="light dark">'
        f'<meta name="generator" content="{esc(generator)}">'
        # no request may leave the file, and no script but the page's own may run: the browser enforces both
        f'<meta http-equiv="Content-Security-Policy" content="{esc(policy)}">'
        f"<title>{esc(title)}</title><style>{CSS}</style>"
        + "".join(f'<style id="{esc(ident)}"></style>' for ident in sheets)
        + "</head><body>"
        f'<nav aria-label="sections">{links}</nav>{body}'
        f"{script_json('report-figures', figures)}{script_json('report-animations', animations)}"
        f'<script type="text/plain" id="plotly-js">{library}</script>'
        f"<script>{JS}</script></body></html>\n"
    )
