"""A real headless browser, to check that a page such as the HTML view
(:mod:`planner.io.html_view`) is drawn without errors: Debian's Chromium, driven over the
DevTools protocol. The tests and ``benchmarks/html_view_demo.py`` use it; nothing else in the
library does, so importing it starts no browser.

:func:`find_chromium` finds Chromium or, when asked, installs it with apt-get (as root, as CI
runs);
:func:`load_page` opens a local page in it, waits until it is drawn and returns the console
errors, uncaught exceptions and failed loads it saw, with a PNG screenshot.

The protocol runs over ``--remote-debugging-pipe`` (JSON messages, NUL-terminated, on file
descriptors 3 and 4 of the browser), so no websocket client or driver binary is needed. The
host resolver maps every name to nothing: a page that reaches for a remote resource (a CDN,
a web font) logs a failed load, which counts as an error here.
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

BROWSER_NAMES = ("chromium", "chromium-browser")
APT_TIMEOUT_S = 900


def find_chromium(install: bool = False) -> tuple[str | None, str]:
    """The Chromium executable; with ``install``, Debian's ``chromium`` package is installed
    where it is missing.

    Returns ``(path, "")`` or ``(None, why it cannot be had)``. Installing needs root and
    apt-get (as on CI and the development machines); it is never done unasked, since it
    changes the machine.
    """
    for name in BROWSER_NAMES:
        found = shutil.which(name)
        if found:
            return found, ""
    if not install:
        return None, "chromium is not installed"
    if shutil.which("apt-get") is None:
        return None, "chromium is not installed and there is no apt-get to install it"
    if os.geteuid() != 0:
        return None, "chromium is not installed and installing it needs root (apt-get)"
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "chromium"]):
        try:
            run = subprocess.run(cmd, env=env, capture_output=True, text=True,
                                 timeout=APT_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return None, f"{' '.join(cmd)} failed: {exc}"
        if run.returncode != 0:
            tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
            return None, f"{' '.join(cmd)} failed (exit {run.returncode}): {' / '.join(tail)}"
    for name in BROWSER_NAMES:
        found = shutil.which(name)
        if found:
            return found, ""
    return None, "apt-get installed chromium but no chromium executable is on PATH"


@dataclass
class PageReport:
    """What the browser saw while loading a page."""

    errors: list[str] = field(default_factory=list)
    """Console errors and assertions, uncaught exceptions and error-level log entries
    (failed loads among them)."""
    messages: list[str] = field(default_factory=list)
    """Every console call and log entry, for diagnosis."""
    ready: bool = False
    """Whether ``ready_js`` came true before the time-out."""
    screenshot: bytes = b""
    """PNG of the viewport."""
    script_value: object = None
    """What ``script`` returned (JSON value)."""


class _Pipe:
    """The browser end of ``--remote-debugging-pipe``: send commands, read replies/events."""

    def __init__(self, proc: subprocess.Popen, to_browser: int, from_browser: int):
        self.proc, self.out, self.inp = proc, to_browser, from_browser
        self.buffer = b""
        self.next_id = 0
        self.events: list[dict] = []

    def _read_message(self, deadline: float) -> dict | None:
        while b"\0" not in self.buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self.inp], [], [], min(left, 0.5))
            if ready:
                chunk = os.read(self.inp, 1 << 20)
                if not chunk:
                    raise RuntimeError("the browser closed its DevTools pipe")
                self.buffer += chunk
            elif self.proc.poll() is not None:
                raise RuntimeError(f"the browser exited ({self.proc.returncode})")
        raw, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, params: dict | None = None, session: str | None = None,
             timeout_s: float = 30.0) -> dict:
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.out, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while True:
            reply = self._read_message(deadline)
            if reply is None:
                raise TimeoutError(f"no reply to {method} in {timeout_s} s")
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            if "method" in reply:
                self.events.append(reply)

    def drain(self, seconds: float) -> None:
        """Collect events for a while (late console messages)."""
        deadline = time.monotonic() + seconds
        while (msg := self._read_message(deadline)) is not None:
            if "method" in msg:
                self.events.append(msg)


def _describe(event: dict) -> tuple[str, bool]:
    """One line for a DevTools event, and whether it is an error."""
    method, p = event["method"], event.get("params", {})
    if method == "Runtime.consoleAPICalled":
        text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
        return f"console.{p.get('type')}: {text}", p.get("type") in ("error", "assert")
    if method == "Runtime.exceptionThrown":
        d = p.get("exceptionDetails", {})
        text = d.get("exception", {}).get("description") or d.get("text", "")
        return f"uncaught: {text} ({d.get('url', '')}:{d.get('lineNumber', '')})", True
    if method == "Log.entryAdded":
        e = p.get("entry", {})
        return (f"log.{e.get('level')} ({e.get('source')}): {e.get('text')} {e.get('url', '')}",
                e.get("level") == "error")
    return method, False


def _above(fd: int, lowest: int = 10) -> int:
    """``fd`` moved to a descriptor number of at least ``lowest``."""
    import fcntl

    moved = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, lowest)
    os.close(fd)
    return moved


def load_page(browser: str, page: str | Path, width: int = 1280, height: int = 800,
              ready_js: str = "document.readyState === 'complete'",
              script: str | None = None, timeout_s: float = 60.0,
              settle_s: float = 0.5) -> PageReport:
    """Open a local page in headless Chromium and report what happened.

    Parameters
    ----------
    browser : str
        The Chromium executable (:func:`find_chromium`).
    page : str or Path
        A local HTML file.
    width, height : int
        Viewport, CSS pixels (the screenshot's size).
    ready_js : str
        A JavaScript expression that is true once the page is drawn; polled after load.
    script : str, optional
        A JavaScript expression run once the page is ready, before the screenshot; a
        promise is awaited, and its JSON value lands in ``script_value``.
    timeout_s : float
        Longest wait for the load and for ``ready_js``, s.
    settle_s : float
        Extra wait after ready, for late console messages and the last frame, s.
    """
    url = Path(page).resolve().as_uri()
    report = PageReport()
    with tempfile.TemporaryDirectory(prefix="microbot-chromium-") as profile:
        cmd_r, cmd_w = os.pipe()  # we write commands; the browser reads them on fd 3
        res_r, res_w = os.pipe()  # the browser writes replies on fd 4; we read them
        # The browser's ends above 9, so that putting them on 3 and 4 overwrites neither.
        cmd_r, res_w = _above(cmd_r), _above(res_w)
        args = [browser, "--headless", "--no-sandbox", "--disable-gpu",
                # WebGL in software (plotly's 3D scenes need it; there is no GPU on CI).
                "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                "--remote-debugging-pipe", f"--user-data-dir={profile}",
                f"--window-size={width},{height}", "--hide-scrollbars", "--mute-audio",
                "--no-first-run", "--no-default-browser-check",
                "--host-resolver-rules=MAP * ~NOTFOUND", "about:blank"]
        env = {**os.environ, "DBUS_SESSION_BUS_ADDRESS": "disabled:"}

        def wire_fds():
            # In the child, before exec: the pipe ends on the descriptors Chromium expects
            # (os.dup2 makes them inheritable; every other descriptor Python opened is not).
            os.dup2(cmd_r, 3)
            os.dup2(res_w, 4)

        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, preexec_fn=wire_fds,
                                close_fds=False, env=env)
        os.close(cmd_r)
        os.close(res_w)
        pipe = _Pipe(proc, cmd_w, res_r)
        try:
            target = pipe.call("Target.createTarget", {"url": "about:blank"},
                               timeout_s=timeout_s)["targetId"]
            session = pipe.call("Target.attachToTarget",
                                {"targetId": target, "flatten": True})["sessionId"]
            for method in ("Runtime.enable", "Log.enable", "Page.enable"):
                pipe.call(method, session=session)
            pipe.call("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1,
                       "mobile": False}, session=session)
            pipe.call("Page.navigate", {"url": url}, session=session)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                value = pipe.call("Runtime.evaluate",
                                  {"expression": f"Boolean({ready_js})", "returnByValue": True},
                                  session=session).get("result", {}).get("value")
                if value:
                    report.ready = True
                    break
                pipe.drain(0.2)
            if script is not None and report.ready:
                reply = pipe.call("Runtime.evaluate",
                                  {"expression": script, "awaitPromise": True,
                                   "returnByValue": True}, session=session,
                                  timeout_s=timeout_s)
                if "exceptionDetails" in reply:
                    report.errors.append(f"script: {reply['exceptionDetails'].get('text')} "
                                         f"{reply.get('result', {}).get('description', '')}")
                report.script_value = reply.get("result", {}).get("value")
            pipe.drain(settle_s)
            shot = pipe.call("Page.captureScreenshot", {"format": "png"}, session=session,
                             timeout_s=timeout_s)
            report.screenshot = base64.b64decode(shot["data"])
            pipe.drain(0.1)
            try:
                pipe.call("Browser.close", timeout_s=5)
            except (RuntimeError, TimeoutError):
                pass
        finally:
            os.close(cmd_w)
            os.close(res_r)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    for event in pipe.events:
        line, is_error = _describe(event)
        if event["method"] in ("Runtime.consoleAPICalled", "Runtime.exceptionThrown",
                               "Log.entryAdded"):
            report.messages.append(line)
            if is_error:
                report.errors.append(line)
    return report


def pixel_spread(png: bytes) -> tuple[int, float]:
    """Number of distinct colours and the standard deviation of the grey levels of a PNG."""
    import io

    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    colours = len(np.unique(img.reshape(-1, 3), axis=0))
    return colours, float(img.mean(axis=2).std())
