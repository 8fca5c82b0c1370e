"""A headless Chromium driven through the DevTools protocol over a pipe
(``--remote-debugging-pipe``: JSON messages separated by NUL bytes, read by the browser
from fd 3 and written to fd 4), so no websocket client and no network port is needed.

``open_page(url)`` loads a page and returns what the tests assert on: the console
errors and uncaught exceptions, the URLs the page requested, the results of
JavaScript expressions, and a PNG screenshot of the whole page.
"""
import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time

#: Debian names the binary chromium; other systems chromium-browser or google-chrome.
CANDIDATES = ("chromium", "chromium-browser", "google-chrome")


def find_chromium() -> str | None:
    """The path of a Chromium binary, or None."""
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class _Pipe:
    def __init__(self, binary: str, profile: str, width: int):
        to_r, self._to_w = os.pipe()  # browser reads fd 3
        self._from_r, from_w = os.pipe()  # browser writes fd 4
        # above 4, so that placing them at 3 and 4 never overwrites one with the other
        to_r, from_w = (self._high(fd) for fd in (to_r, from_w))

        def place():  # in the child, before it closes every fd not in pass_fds
            os.dup2(to_r, 3)
            os.dup2(from_w, 4)
        args = [binary, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
                "--remote-debugging-pipe", f"--user-data-dir={profile}", f"--window-size={width},1000",
                "about:blank"]
        # EHA_BROWSER_DEBUG=1 shows the browser's own log
        log = None if os.environ.get("EHA_BROWSER_DEBUG") else subprocess.DEVNULL
        self.proc = subprocess.Popen(args, pass_fds=(3, 4), preexec_fn=place, stdout=subprocess.DEVNULL, stderr=log)
        os.close(to_r)
        os.close(from_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []

    @staticmethod
    def _high(fd: int) -> int:
        high = fcntl.fcntl(fd, fcntl.F_DUPFD, 10)
        os.close(fd)
        return high

    def send(self, method: str, params: dict | None = None, session: str | None = None, timeout: float = 30):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._to_w, json.dumps(msg).encode() + b"\0")
        reply = self._wait(lambda m: m.get("id") == self._id, timeout)
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def wait_event(self, method: str, timeout: float = 30) -> dict:
        for i, e in enumerate(self.events):
            if e.get("method") == method:
                return self.events.pop(i)
        return self._wait(lambda m: m.get("method") == method, timeout, keep=False)

    def _wait(self, match, timeout: float, keep: bool = True) -> dict:
        end = time.monotonic() + timeout
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                msg = json.loads(raw)
                if match(msg):
                    if not keep and "method" in msg:
                        self.events.append(dict(msg))  # an event is also recorded
                    return msg
                self.events.append(msg)
            left = end - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                raise TimeoutError("no answer from chromium")
            ready, _, _ = select.select([self._from_r], [], [], left)
            if ready:
                chunk = os.read(self._from_r, 1 << 20)
                if not chunk:
                    raise TimeoutError("chromium closed the pipe")
                self._buf += chunk

    def close(self):
        try:
            self.send("Browser.close", timeout=5)
        except (OSError, RuntimeError, TimeoutError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to_w)
        os.close(self._from_r)


def open_page(url: str, expressions: dict | None = None, width: int = 1280, binary: str | None = None) -> dict:
    """Load ``url`` in a fresh headless Chromium and look at it.

    Parameters
    ----------
    url : str
        The page (a ``file://`` URL).
    expressions : dict, optional
        ``{name: JavaScript expression}`` evaluated after the load event (values
        returned by value).
    width : int
        Viewport width [CSS px] (device scale factor 1).
    binary : str, optional
        The browser (default ``find_chromium()``).

    Returns
    -------
    dict
        ``errors`` (console errors and warnings, uncaught exceptions, failed loads, log
        entries of level error), ``requests`` (every URL requested), ``values`` (of
        ``expressions``), ``png`` (screenshot of the whole page, bytes).
    """
    binary = binary or find_chromium()
    with tempfile.TemporaryDirectory(prefix="eha-chromium-") as profile:
        pipe = _Pipe(binary, profile, width)
        try:
            target = pipe.send("Target.createTarget", {"url": "about:blank"})["targetId"]
            session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Runtime", "Log", "Page", "Network"):
                pipe.send(f"{domain}.enable", session=session)
            pipe.send("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": 1000, "deviceScaleFactor": 1, "mobile": False}, session=session)
            pipe.send("Page.navigate", {"url": url}, session=session)
            pipe.wait_event("Page.loadEventFired")
            values = {}
            for name, expr in (expressions or {}).items():
                r = pipe.send("Runtime.evaluate", {"expression": expr, "returnByValue": True}, session=session)
                if "exceptionDetails" in r:
                    raise RuntimeError(f"{name}: {r['exceptionDetails']}")
                values[name] = r["result"].get("value")
            size = pipe.send("Page.getLayoutMetrics", session=session)["cssContentSize"]
            shot = pipe.send("Page.captureScreenshot", {
                "format": "png", "captureBeyondViewport": True,
                "clip": {"x": 0, "y": 0, "width": width, "height": size["height"], "scale": 1}}, session=session)
            time.sleep(0.2)  # late console messages
            try:
                pipe.send("Runtime.evaluate", {"expression": "1"}, session=session, timeout=5)
            except (RuntimeError, TimeoutError):
                pass
            events = list(pipe.events)
        finally:
            pipe.close()
    errors, requests = [], []
    for e in events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.exceptionThrown":
            errors.append(f"exception: {p['exceptionDetails'].get('text')} "
                          f"{p['exceptionDetails'].get('exception', {}).get('description', '')}")
        elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "warning", "assert"):
            errors.append(f"console.{p['type']}: {[a.get('value', a.get('description')) for a in p['args']]}")
        elif m == "Log.entryAdded" and p["entry"]["level"] in ("error", "warning"):
            errors.append(f"log {p['entry']['level']}: {p['entry']['text']} ({p['entry'].get('url', '')})")
        elif m == "Network.loadingFailed":
            errors.append(f"load failed: {p.get('errorText')}")
        elif m == "Network.requestWillBeSent":
            requests.append(p["request"]["url"])
    return {"errors": errors, "requests": requests, "values": values, "png": base64.b64decode(shot["data"])}
