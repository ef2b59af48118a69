"""Load a report in headless Chromium and say what the browser saw: plots, errors, requests, timings.
Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
JSON messages ended by NUL on file descriptors 3 and 4), so nothing beyond the standard
library is needed and no port is opened. The page is loaded from its file, the script
is awaited until it marks the page ready (every plot drawn), and the browser reports
every console message, uncaught exception and network request while it ran.
"""

from __future__ import annotations

import base64
import io
import json
import os
import queue
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from ..errors import ConfigError, OmnilpvError

__all__ = ["BrowserCheck", "check_in_browser", "find_chromium"]

_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


def find_chromium() -> str | None:
    """The path of a Chromium (or Chrome) executable, ``$OMNILPV_CHROMIUM`` first; ``None`` if there is none."""
    env = os.environ.get("OMNILPV_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for name in _CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


@dataclass(frozen=True)
class BrowserCheck:
    """What headless Chromium saw when it loaded a report."""

    ready: bool
    """The page's script finished: every plot drawn."""
    plots: int
    """Elements ``.js-plotly-plot`` (plots Plotly drew)."""
    plot_svgs: int
    """Elements ``.main-svg`` (Plotly's drawing surfaces)."""
    canvases: int
    animation_text: str
    """What the first animation's readout shows (``t = ... s``) once drawn."""
    errors: tuple[str, ...]
    """Console errors and warnings, uncaught exceptions, failed loads."""
    requests: tuple[str, ...]
    """Every URL the page requested that is not the file itself or a ``data:`` URI."""
    load_ms: float
    """``loadEventEnd`` of the navigation (file read, parsed, scripts run) [ms]."""
    paint_ms: float
    """First contentful paint: text, tables and figures on screen [ms]."""
    script_ms: float
    """When plotly.js (run after the first paint) had been parsed and run [ms]; -1 without plots."""
    ready_ms: float
    """When the page's script marked every plot drawn, from the start of the navigation [ms]."""
    cpu_s: float
    """CPU time [s] all of Chromium's processes spent from the navigation until the page was ready: what
    the load costs on an idle machine, where wall-clock times on a busy one are inflated by waiting."""
    main_thread_s: float
    """CPU time of the page's main thread until ready (DevTools ``ThreadTime``) [s]: a page load is one
    thread's work, so this is about the wall-clock load time on an idle machine."""
    background: str
    """Computed background colour of the body (theme check)."""
    pixel_std: float
    """Standard deviation of the screenshot's grey levels: zero for a blank page."""
    screenshot: bytes = field(repr=False)
    pdf: bytes = field(default=b"", repr=False)
    """The page printed (``pdf=True``): A4, backgrounds as the print style sheet sets them."""
    evaluated: tuple[Any, ...] = ()
    """The values of the ``evaluate`` expressions, in order."""
    print_hides: tuple[str, ...] = ()
    """With ``pdf=True``: the page's controls (navigation, buttons) hidden by the print style sheet."""
    console: tuple[str, ...] = ()
    """Every console message of the page, of any level (``console.log`` too), as ``type: text``."""

    @property
    def ok(self) -> bool:
        return self.ready and not self.errors and not self.requests and self.pixel_std > 1.0


class _Pipe:
    """The DevTools protocol over Chromium's pipe: commands with ids, events queued."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc, self.next_id = proc, 0
        self.replies: dict[int, dict[str, Any]] = {}
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.cond = threading.Condition()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        buf = b""
        assert self.proc.stdout is not None
        stdout = cast("io.BufferedReader", self.proc.stdout)  # stdout=PIPE with default buffering
        while True:
            chunk = stdout.read1(1 << 16)
            if not chunk:
                with self.cond:
                    self.cond.notify_all()
                return
            buf += chunk
            *messages, buf = buf.split(b"\0")
            for raw in messages:
                msg = json.loads(raw)
                if "id" in msg:
                    with self.cond:
                        self.replies[msg["id"]] = msg
                        self.cond.notify_all()
                else:
                    self.events.put(msg)

    def send(
        self, method: str, params: dict[str, Any] | None = None, *, session: str | None = None, timeout: float = 30.0
    ) -> dict[str, Any]:
        self.next_id += 1
        ident = self.next_id
        msg: dict[str, Any] = {"id": ident, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(msg).encode() + b"\0")
        self.proc.stdin.flush()
        deadline = time.monotonic() + timeout
        with self.cond:
            while ident not in self.replies:
                left = deadline - time.monotonic()
                if left <= 0 or not self.reader.is_alive():
                    raise OmnilpvError(f"chromium did not answer {method} within {timeout:g} s")
                self.cond.wait(left)
            reply = self.replies.pop(ident)
        if "error" in reply:
            raise OmnilpvError(f"chromium refused {method}: {reply['error'].get('message')}")
        return reply.get("result", {})

    def drain(self) -> list[dict[str, Any]]:
        out = []
        while True:
            try:
                out.append(self.events.get_nowait())
            except queue.Empty:
                return out


_MEASURE = """(() => {
  const nav = performance.getEntriesByType("navigation")[0] || {};
  const out = document.querySelector(".anim output");
  return JSON.stringify({
    ready: document.documentElement.dataset.ready === "true",
    plots: document.querySelectorAll(".js-plotly-plot").length,
    svgs: document.querySelectorAll(".main-svg").length,
    canvases: document.querySelectorAll("canvas").length,
    anim: out ? out.textContent : "",
    load: nav.loadEventEnd || -1,
    paint: (performance.getEntriesByName("first-contentful-paint")[0] || {}).startTime || -1,
    readyMs: window.reportReadyMs || -1,
    scriptMs: window.reportScriptMs || -1,
    background: getComputedStyle(document.body).backgroundColor,
  });
})()"""


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` and all its descendants (Linux ``/proc``; 0 elsewhere)."""
    ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    stats: dict[int, tuple[int, float]] = {}
    for entry in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields_ = entry.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        # after the command name: state ppid ... utime (12th) stime (13th)
        stats[int(entry.parent.name)] = (int(fields_[1]), (int(fields_[11]) + int(fields_[12])) / ticks)
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        if p in stats:
            total += stats[p][1]
        todo += [c for c, (ppid, _) in stats.items() if ppid == p]
    return total


def _pixel_std(png: bytes) -> float:
    import numpy as np
    from PIL import Image  # Pillow comes with matplotlib

    grey = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    return float(grey.std())


def _console_text(params: dict[str, Any]) -> str:
    return " ".join(str(a.get("value", a.get("description", ""))) for a in params.get("args", []))


def _describe(event: dict[str, Any]) -> str | None:
    """One line for an event that is an error or a warning of the page, else ``None``."""
    method, p = event.get("method"), event.get("params", {})
    if method == "Runtime.exceptionThrown":
        d = p.get("exceptionDetails", {})
        return f"uncaught: {d.get('exception', {}).get('description') or d.get('text')}"
    if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "warning", "assert"):
        return f"console.{p['type']}: {_console_text(p)}"
    if method == "Log.entryAdded" and p.get("entry", {}).get("level") in ("error", "warning"):
        e = p["entry"]
        return f"log {e.get('level')} ({e.get('source')}): {e.get('text')}"
    if method == "Network.loadingFailed":
        return f"failed to load: {p.get('errorText')}"
    return None


def check_in_browser(
    path: str | Path,
    *,
    width: int = 1280,
    height: int = 1600,
    color_scheme: str = "light",
    pdf: bool = False,
    evaluate: Sequence[str] = (),
    timeout: float = 60.0,
    chromium: str | None = None,
) -> BrowserCheck:
    """Load ``path`` in headless Chromium, wait until its plots are drawn, and report what it saw.

    Parameters
    ----------
    path : path
        The HTML file.
    width, height : int
        Viewport [CSS pixels]; the screenshot is of the viewport.
    color_scheme : {"light", "dark"}
        The emulated ``prefers-color-scheme``.
    pdf : bool
        Also print the page to PDF (after the screenshot), as a user's "print" would.
    evaluate : sequence of str
        JavaScript expressions evaluated in order once the page is ready and photographed (to drive it:
        move a slider, click a button); their values (a promise's once it settles) are returned in
        ``evaluated``.
    timeout : float
        Seconds to wait for the page to be ready.
    chromium : str, optional
        The browser executable (default: :func:`find_chromium`).

    Raises
    ------
    ConfigError
        When no Chromium is found or ``path`` is not a file.
    OmnilpvError
        When the browser stops answering.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise ConfigError(
            "no chromium found: install Debian's chromium (apt-get install chromium) or set "
            "OMNILPV_CHROMIUM to the browser's path"
        )
    target = Path(path).resolve()
    if not target.is_file():
        raise ConfigError(f"check_in_browser: {str(target)!r} is not a file")
    if color_scheme not in ("light", "dark"):
        raise ConfigError(f"color_scheme must be 'light' or 'dark', got {color_scheme!r}")
    url = target.as_uri()
    with tempfile.TemporaryDirectory(prefix="omnilpv-chromium-") as profile:
        args = [
            exe,
            "--headless=new",
            "--disable-gpu",
            "--no-sandbox",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-dev-shm-usage",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--metrics-recording-only",
            "--mute-audio",
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            "--remote-debugging-pipe",
            "--enable-logging=stderr",
            "--v=0",
        ]
        # the protocol wants the pipe on fds 3 (commands in) and 4 (answers out)
        proc = subprocess.Popen(
            ["sh", "-c", 'exec "$0" "$@" 3<&0 4>&1 </dev/null >/dev/null', *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        try:
            return _run(_Pipe(proc), proc.pid, url, width, height, color_scheme, timeout, pdf, tuple(evaluate))
        finally:
            try:
                if proc.stdin:
                    proc.stdin.close()
                proc.wait(timeout=5)
                if proc.stdout:
                    proc.stdout.close()
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _run(
    cdp: _Pipe,
    pid: int,
    url: str,
    width: int,
    height: int,
    color_scheme: str,
    timeout: float,
    pdf: bool,
    evaluate: tuple[str, ...],
) -> BrowserCheck:
    target_id = cdp.send("Target.createTarget", {"url": "about:blank"})["targetId"]
    session = cdp.send("Target.attachToTarget", {"targetId": target_id, "flatten": True})["sessionId"]
    for domain in ("Runtime", "Log", "Network", "Page", "Performance"):
        cdp.send(f"{domain}.enable", session=session)
    cdp.send(
        "Emulation.setDeviceMetricsOverride",
        {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
        session=session,
    )
    cdp.send(
        "Emulation.setEmulatedMedia",
        {"features": [{"name": "prefers-color-scheme", "value": color_scheme}]},
        session=session,
    )
    cdp.drain()
    cpu_before = _cpu_seconds(pid)
    cdp.send("Page.navigate", {"url": url}, session=session)
    deadline = time.monotonic() + timeout
    measured: dict[str, Any] = {}
    while time.monotonic() < deadline:
        result = cdp.send("Runtime.evaluate", {"expression": _MEASURE, "returnByValue": True}, session=session)
        measured = json.loads(result.get("result", {}).get("value") or "{}")
        if measured.get("ready") and measured.get("load", -1) > 0:
            break
        time.sleep(0.05)
    cpu = _cpu_seconds(pid) - cpu_before
    metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics", session=session)["metrics"]}
    time.sleep(0.1)  # the animation's first frame is drawn on the next resize callback
    result = cdp.send("Runtime.evaluate", {"expression": _MEASURE, "returnByValue": True}, session=session)
    measured = json.loads(result.get("result", {}).get("value") or "{}") or measured
    shot = base64.b64decode(cdp.send("Page.captureScreenshot", {"format": "png"}, session=session)["data"])
    values = []
    for expression in evaluate:
        reply = cdp.send(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": True},
            session=session,
            timeout=timeout,
        )
        if "exceptionDetails" in reply:
            raise OmnilpvError(f"evaluate {expression!r}: {reply['exceptionDetails'].get('text')}")
        values.append(reply.get("result", {}).get("value"))
    printed, hidden = b"", ()
    if pdf:
        cdp.send("Emulation.setEmulatedMedia", {"media": "print"}, session=session)
        probe = (
            "JSON.stringify([...document.querySelectorAll('nav, .controls, button.copy')]"
            ".filter(e => getComputedStyle(e).display === 'none').map(e => e.tagName.toLowerCase()"
            " + (e.className ? '.' + e.className : '')))"
        )
        hidden = tuple(
            json.loads(
                cdp.send("Runtime.evaluate", {"expression": probe, "returnByValue": True}, session=session)["result"][
                    "value"
                ]
            )
        )
        printed = base64.b64decode(
            cdp.send(
                "Page.printToPDF",
                {"printBackground": True, "paperWidth": 8.27, "paperHeight": 11.69},
                session=session,
                timeout=timeout,
            )["data"]
        )
    events = cdp.drain()
    try:
        cdp.send("Browser.close", timeout=5)
    except OmnilpvError:
        pass
    errors = tuple(line for line in map(_describe, events) if line)
    console = tuple(
        f"{e['params'].get('type')}: {_console_text(e['params'])}"
        for e in events
        if e.get("method") == "Runtime.consoleAPICalled"
    )
    requested = [e["params"]["request"]["url"] for e in events if e.get("method") == "Network.requestWillBeSent"]
    requests = tuple(u for u in requested if u != url and not u.startswith("data:"))
    return BrowserCheck(
        ready=bool(measured.get("ready")),
        plots=int(measured.get("plots", 0)),
        plot_svgs=int(measured.get("svgs", 0)),
        canvases=int(measured.get("canvases", 0)),
        animation_text=str(measured.get("anim", "")),
        errors=errors,
        requests=requests,
        load_ms=float(measured.get("load", -1)),
        paint_ms=float(measured.get("paint", -1)),
        script_ms=float(measured.get("scriptMs", -1)),
        ready_ms=float(measured.get("readyMs", -1)),
        cpu_s=cpu,
        main_thread_s=float(metrics.get("ThreadTime", -1.0)),
        background=str(measured.get("background", "")),
        pixel_std=_pixel_std(shot),
        screenshot=shot,
        pdf=printed,
        evaluated=tuple(values),
        print_hides=hidden,
        console=console,
    )
