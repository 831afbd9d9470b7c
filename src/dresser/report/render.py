"""Stills of a report page with headless Chromium, driven over the DevTools protocol on a pipe.

No browser-automation package: Chromium's ``--remote-debugging-pipe`` reads JSON commands on fd 3 and writes
answers and events on fd 4 (each message ends with a NUL byte). :class:`Browser` opens a page, records console
errors, uncaught exceptions and every network request, evaluates JavaScript and takes screenshots. WebGL runs
on SwiftShader (software), so this works on machines with no GPU and no display.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from ..errors import ExternalToolError as BrowserError

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
FLAGS = ["--headless", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--disable-extensions", "--mute-audio",
         "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--hide-scrollbars"]


def find_chromium():
    """Path of a Chromium-family browser: ``$DRESSER_CHROMIUM`` or the first of :data:`CANDIDATES` on PATH."""
    env = os.environ.get("DRESSER_CHROMIUM")
    if env:
        return env
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


READY = "document.documentElement.dataset.ready === '1'"  # the viewer drew its first frame


class Browser:
    """One headless Chromium with one page. Use as a context manager."""

    def __init__(self, size=(1280, 800), executable=None, timeout=60.0):
        exe = executable or find_chromium()
        if not exe:
            raise BrowserError("no Chromium found: install Debian's 'chromium' package or set DRESSER_CHROMIUM")
        self.timeout = timeout
        self.size = size
        self._profile = tempfile.mkdtemp(prefix="dresser-chromium-")
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()
        flags = list(FLAGS)
        if hasattr(os, "geteuid") and os.geteuid() == 0 or os.environ.get("DRESSER_CHROMIUM_NO_SANDBOX"):
            flags.append("--no-sandbox")  # Chromium refuses to start its sandbox as root

        def wire():  # in the child: the protocol pipe on fds 3 (commands in) and 4 (answers out)
            a, b = os.dup(to_browser_r), os.dup(from_browser_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self._proc = subprocess.Popen(
            [exe, *flags, f"--user-data-dir={self._profile}", f"--window-size={size[0]},{size[1]}",
             "--remote-debugging-pipe", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            preexec_fn=wire, pass_fds=(3, 4), close_fds=True)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._next = 0
        self._answers = {}
        self._events = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.console = []  # (level, text) of console messages, log entries and exceptions
        self.requests = []  # every URL the page asked for
        try:
            target = self.call("Target.createTarget", url="about:blank")["targetId"]
            self._session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                self.call(f"{domain}.enable", session=True)
            self.call("Emulation.setDeviceMetricsOverride", session=True, width=size[0], height=size[1],
                      deviceScaleFactor=1, mobile=False)
        except BaseException:
            self.close()
            raise

    # -- protocol --------------------------------------------------------------------------------------------
    def _read(self):
        buf = b""
        while True:
            try:
                chunk = os.read(self._from_browser, 1 << 20)
            except OSError:
                chunk = b""
            if not chunk:
                with self._cond:
                    self._answers[None] = "closed"
                    self._cond.notify_all()
                return
            buf += chunk
            *messages, buf = buf.split(b"\0")
            with self._cond:
                for m in messages:
                    msg = json.loads(m)
                    if "id" in msg:
                        self._answers[msg["id"]] = msg
                    else:
                        self._event(msg)
                self._cond.notify_all()

    def _event(self, msg):
        method, p = msg.get("method"), msg.get("params", {})
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "warning", "assert"):
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
            self.console.append((p["type"], text))
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            self.console.append(("exception", d.get("exception", {}).get("description") or d.get("text", "")))
        elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            self.console.append(("log", p["entry"].get("text", "")))
        elif method == "Network.requestWillBeSent":
            self.requests.append(p.get("request", {}).get("url", ""))
        self._events.append(method)

    def call(self, method, session=False, **params):
        """Send one command and wait for its answer (raises :class:`BrowserError` on a protocol error)."""
        self._next += 1
        msg = {"id": self._next, "method": method, "params": params}
        if session:
            msg["sessionId"] = self._session
        os.write(self._to_browser, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        with self._cond:
            while self._next not in self._answers:
                if None in self._answers:
                    raise BrowserError(f"Chromium closed the connection during {method}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise BrowserError(f"Chromium did not answer {method} within {self.timeout:g} s")
                self._cond.wait(left)
            answer = self._answers.pop(self._next)
        if "error" in answer:
            raise BrowserError(f"{method}: {answer['error'].get('message')}")
        return answer.get("result", {})

    # -- page --------------------------------------------------------------------------------------------------
    def open(self, path_or_url, fragment="", ready=READY):
        """Load a file (or URL) and wait until the JavaScript expression ``ready`` is true."""
        url = str(path_or_url)
        if "://" not in url:
            url = Path(url).resolve().as_uri()
        base = url
        if fragment:
            url += "#" + fragment
        self.call("Page.navigate", session=True, url=url)
        self.wait_for(f"location.href.split('#')[0] === {json.dumps(base)} && ({ready})")

    def evaluate(self, expression):
        r = self.call("Runtime.evaluate", session=True, expression=expression, returnByValue=True,
                      awaitPromise=True)
        if "exceptionDetails" in r:
            d = r["exceptionDetails"]
            raise BrowserError(f"page script failed: {d.get('exception', {}).get('description') or d.get('text')}")
        return r.get("result", {}).get("value")

    def wait_for(self, expression, timeout=None):
        deadline = time.monotonic() + (timeout or self.timeout)
        while True:
            try:
                if self.evaluate(f"Boolean({expression})"):
                    return
            except BrowserError:
                pass
            errors = [t for level, t in self.console if level in ("exception", "error")]
            if errors:
                raise BrowserError(f"the page failed: {errors[0]}")
            if time.monotonic() > deadline:
                raise BrowserError(f"the page did not get ready within {timeout or self.timeout:g} s")
            time.sleep(0.05)

    def screenshot(self):
        """PNG bytes of the viewport."""
        data = self.call("Page.captureScreenshot", session=True, format="png", fromSurface=True)["data"]
        return base64.b64decode(data)

    def close(self):
        try:
            if self._proc.poll() is None:
                try:
                    msg = {"id": 10 ** 9, "method": "Browser.close", "params": {}}
                    os.write(self._to_browser, json.dumps(msg).encode() + b"\0")
                    self._proc.wait(5)
                except (OSError, subprocess.TimeoutExpired):
                    self._proc.kill()
                    self._proc.wait()
        finally:
            for fd in (self._to_browser, self._from_browser):
                try:
                    os.close(fd)
                except OSError:
                    pass
            shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


READY_OR_FOREIGN = f"({READY}) || (document.readyState === 'complete' && !document.getElementById('dresser-scene'))"


def render_page(page, out_png, *, view="front", mode=None, layers_off=(), layers_on=(), color=None, result=None,
                xray=False, size=(1280, 800), timeout=90.0):
    """Render a report page to ``out_png`` (atomically) as a still: no controls, the 3D view filling the picture."""
    from ..io.common import atomic_path

    opts = {"still": "1", "view": view}
    if mode:
        opts["mode"] = mode
    if layers_off:
        opts["hide"] = ",".join(layers_off)
    if layers_on:
        opts["show"] = ",".join(layers_on)
    if color:
        opts["color"] = color
    if result is not None:
        opts["result"] = str(result)
    if xray:
        opts["xray"] = "1"
    fragment = "&".join(f"{k}={v}" for k, v in opts.items())
    with Browser(size=size, timeout=timeout) as b:
        b.open(page, fragment, ready=READY_OR_FOREIGN)
        if not b.evaluate(READY):
            raise BrowserError(f"{page}: not a dresser report page (no 3D scene in it)")
        png = b.screenshot()
    with atomic_path(out_png) as tmp:
        Path(tmp).write_bytes(png)
    return out_png


def render_stills(inputs, output, *, size="1280x800", **view):
    """A PNG ``output`` of a report page written by dresser (``inputs`` that one ``.html``), or of result files shown
    together (mesh and hair files, put on a page of their own first); ``size`` 'WxH' in pixels (16 to 8192 each),
    ``view`` the options of :func:`render_page`. The output is checked first: a ``.png`` that is no input."""
    import re

    from ..errors import ValidationError
    from ..io.common import check_output

    m = re.fullmatch(r"(\d+)x(\d+)", size)
    if not m or not (16 <= int(m[1]) <= 8192 and 16 <= int(m[2]) <= 8192):
        raise ValidationError(f"--size {size}: expected WIDTHxHEIGHT in pixels, 16 to 8192 each")
    if Path(output).suffix.lower() != ".png":
        raise ValidationError(f"-o {output}: the picture is a PNG; name it .png")
    check_output(output, inputs)
    pages = [p for p in inputs if Path(p).suffix.lower() in (".html", ".htm")]
    kw = dict(view, size=(int(m[1]), int(m[2])))
    if pages:
        if len(inputs) > 1:
            raise ValidationError("give one report page, or mesh / hair files, not both")
        if not Path(pages[0]).is_file():
            raise FileNotFoundError(2, "No such file", pages[0])
        render_page(pages[0], output, **kw)
        return
    from .files_page import files_page
    from .page import write_page

    page = files_page(inputs)
    with tempfile.TemporaryDirectory(prefix="dresser-render-") as tmp:
        path = Path(tmp) / "scene.html"
        write_page(path, page)
        render_page(path, output, **kw)
