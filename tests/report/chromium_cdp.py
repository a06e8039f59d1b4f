"""Drive Debian's headless Chromium over the DevTools protocol on a pipe
(``--remote-debugging-pipe``: JSON messages, NUL-terminated, on fds 3/4).

The test harness (not the report) asks the browser what it loaded: every
network request, console messages and exceptions, and whether each <img>
was decoded (``complete`` and ``naturalWidth > 0``). The report itself holds
no script.
"""
from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-quic",
    "--no-first-run", "--disable-component-update", "--disable-sync", "--hide-scrollbars",
    "--disable-extensions", "--mute-audio",
]


def chromium_binary() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


@dataclass
class PageReport:
    requests: list[str] = field(default_factory=list)  # every URL the page asked for
    console_errors: list[str] = field(default_factory=list)
    images: list[dict[str, Any]] = field(default_factory=list)  # {src, complete, width, height}
    title: str = ""
    page_height: int = 0
    screenshot_png: bytes = b""
    text: str = ""  # document.body.innerText: what a person reads
    probe: Any = None  # the value of inspect_page's ``probe`` expression


class _Pipe:
    def __init__(self, proc: subprocess.Popen, wfd: int, rfd: int) -> None:
        self.proc, self.wfd, self.rfd = proc, wfd, rfd
        self.buf = b""
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> int:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.wfd, json.dumps(msg).encode() + b"\0")
        return self.next_id

    def _read_one(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from chromium")
            r, _, _ = select.select([self.rfd], [], [], left)
            if r:
                chunk = os.read(self.rfd, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the pipe (exit {self.proc.poll()})")
                self.buf += chunk
        raw, self.buf = self.buf.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, params: dict | None = None, session: str | None = None,
             timeout: float = 30.0) -> dict[str, Any]:
        mid = self.send(method, params, session)
        deadline = time.monotonic() + timeout
        while True:
            m = self._read_one(deadline)
            if m.get("id") == mid:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def wait_event(self, method: str, timeout: float = 30.0) -> dict[str, Any]:
        for i, m in enumerate(self.events):
            if m.get("method") == method:
                return self.events.pop(i)
        deadline = time.monotonic() + timeout
        while True:
            m = self._read_one(deadline)
            if m.get("method") == method:
                return m
            self.events.append(m)


def inspect_page(url: str, width: int = 1280, timeout: float = 60.0, wait_for: str | None = None,
                 probe: str | None = None) -> PageReport:
    """Load ``url`` in a fresh headless Chromium profile; return what it saw
    and a full-page PNG screenshot ``width`` CSS px wide. ``wait_for``: a
    JavaScript expression polled after the load until it is true (a page
    that fetches its data); ``probe``: an expression whose JSON-able value
    is returned in ``PageReport.probe``."""
    exe = chromium_binary()
    if exe is None:
        raise RuntimeError("chromium not installed")
    to_chrome_r, to_chrome_w = os.pipe()
    from_chrome_r, from_chrome_w = os.pipe()
    profile = tempfile.mkdtemp(prefix="calsvc-chromium-")
    # chromium reads commands on fd 3 and answers on fd 4. dup2 leaves the
    # copies inheritable; every other fd of ours is close-on-exec (Python's
    # default), so close_fds=False leaks nothing else.
    def _move_fds() -> None:
        a = fcntl.fcntl(to_chrome_r, fcntl.F_DUPFD, 10)  # out of the way of 3 and 4 first
        b = fcntl.fcntl(from_chrome_w, fcntl.F_DUPFD, 10)
        os.dup2(a, 3)
        os.dup2(b, 4)
        os.set_inheritable(3, True)
        os.set_inheritable(4, True)

    proc = subprocess.Popen(
        [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-pipe", "about:blank"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        preexec_fn=_move_fds, close_fds=False,
    )
    os.close(to_chrome_r)
    os.close(from_chrome_w)
    pipe = _Pipe(proc, to_chrome_w, from_chrome_r)
    out = PageReport()
    try:
        target = pipe.call("Target.createTarget", {"url": "about:blank"}, timeout=timeout)["targetId"]
        sess = pipe.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for dom in ("Page", "Runtime", "Log", "Network"):
            pipe.call(f"{dom}.enable", session=sess)
        pipe.call("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": 900, "deviceScaleFactor": 1, "mobile": False}, session=sess)
        pipe.events.clear()
        pipe.call("Page.navigate", {"url": url}, session=sess)
        pipe.wait_event("Page.loadEventFired", timeout=timeout)
        if wait_for is not None:
            deadline = time.monotonic() + timeout
            while True:
                r = pipe.call("Runtime.evaluate", {"expression": f"Boolean({wait_for})", "returnByValue": True},
                              session=sess)
                if r["result"].get("value") is True:
                    break
                if time.monotonic() > deadline:
                    raise TimeoutError(f"page never satisfied {wait_for!r}")
                time.sleep(0.2)
        if probe is not None:
            r = pipe.call("Runtime.evaluate", {"expression": f"JSON.stringify({probe})", "returnByValue": True},
                          session=sess)
            out.probe = json.loads(r["result"]["value"])
        js = ("JSON.stringify({title: document.title, h: document.documentElement.scrollHeight,"
              " text: document.body ? document.body.innerText : '',"
              " imgs: Array.from(document.images).map(i => ({src: i.getAttribute('src').slice(0, 40),"
              " complete: i.complete, width: i.naturalWidth, height: i.naturalHeight}))})")
        res = pipe.call("Runtime.evaluate", {"expression": js, "returnByValue": True}, session=sess)
        page = json.loads(res["result"]["value"])
        out.title, out.page_height, out.images = page["title"], int(page["h"]), page["imgs"]
        out.text = page["text"]
        pipe.call("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": min(out.page_height, 16000), "deviceScaleFactor": 1,
                   "mobile": False}, session=sess)
        shot = pipe.call("Page.captureScreenshot", {"format": "png"}, session=sess, timeout=timeout)
        out.screenshot_png = base64.b64decode(shot["data"])
        for m in pipe.events:
            meth, p = m.get("method"), m.get("params", {})
            if meth == "Network.requestWillBeSent":
                out.requests.append(p["request"]["url"])
            elif meth == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.console_errors.append(str((d.get("exception") or {}).get("description") or d.get("text"))[:500])
            elif meth == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert", "warning"):
                out.console_errors.append(json.dumps(p.get("args", []))[:500])
            elif meth == "Log.entryAdded" and p.get("entry", {}).get("level") in ("error", "warning"):
                out.console_errors.append(p["entry"].get("text", "")[:500])
            elif meth == "Network.loadingFailed":
                out.console_errors.append(f"loading failed: {p.get('errorText')}")
        try:
            pipe.send("Browser.close")
        except OSError:
            pass
    finally:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        os.close(to_chrome_w)
        os.close(from_chrome_r)
        shutil.rmtree(profile, ignore_errors=True)
    return out


def report_url(path: Path) -> str:
    return path.resolve().as_uri()
