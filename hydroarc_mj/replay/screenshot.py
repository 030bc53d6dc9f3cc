"""A recording in Rerun's web viewer, as a user sees it, screenshotted in headless Chromium (WebGL).

    hydroarc study --out /tmp/shot --case load --controller observer
    hydroarc screenshot /tmp/shot/load-observer.rrd --out docs/replay.png --click 1110,50

(``--click 1110,50`` opens the "estimates" tab of a 1600x900 page.)

Serves the recording with ``rerun --serve-web`` on the loopback interface only, opens the viewer in
headless Chromium (software WebGL through SwiftShader; every host name but the loopback one resolves to
nothing, so the page can reach nothing else), waits ``wait`` seconds of real time for the viewer to
load and play, and saves a screenshot of the page. The Rerun CLI collects usage statistics unless told
not to: this runs ``rerun analytics disable`` first, and sets ``RERUN_ANALYTICS=0`` for the server too.
Needs the ``rerun`` CLI of rerun-sdk and Chromium (Debian: ``apt-get install chromium``); the DevTools
connection uses ``websockets``.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

LOOPBACK = "127.0.0.1"
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--hide-scrollbars", "--mute-audio",
    f"--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE {LOOPBACK}, EXCLUDE localhost",
)
PNG_COLOURS = 256   # an adaptive palette keeps the screenshot small (flat UI colours)
START_TIMEOUT = 30.0   # [s] for the server and the browser to answer
CLICK_SETTLE = 3.0     # [s] after each click, for the software renderer to draw the new state


def free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float = START_TIMEOUT) -> bytes:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.read()
        except OSError:
            if time.monotonic() > deadline:
                raise RuntimeError(f"nothing answered at {url} within {timeout:.0f} s") from None
            time.sleep(0.3)


def stop(proc: subprocess.Popen) -> None:
    """Stop a process started in a session of its own, and its children (its process group)."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


class DevTools:
    """The few Chrome DevTools Protocol calls this needs, over one page's websocket."""

    def __init__(self, ws):
        self.ws = ws
        self.next_id = 0

    def call(self, method: str, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def click(self, x: float, y: float) -> None:
        for kind in ("mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)


def screenshot(rrd: Path, out: Path, width: int, height: int, wait: float, chromium: str, rerun: str,
               fragment: str = "", clicks=(), theme: str = "light") -> None:
    env = dict(os.environ, RERUN_ANALYTICS="0")
    subprocess.run([rerun, "analytics", "disable"], env=env, check=True, capture_output=True)
    grpc_port, web_port, devtools_port = free_port(), free_port(), free_port()
    # each in a session of its own, so that stopping it stops its children too (the rerun entry point runs
    # the CLI binary as a child; Chromium runs many)
    server = subprocess.Popen([rerun, "--serve-web", "--bind", LOOPBACK, "--port", str(grpc_port),
                               "--web-viewer-port", str(web_port), str(rrd)], env=env, start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    profile = tempfile.mkdtemp(prefix="hydroarc-chromium-")
    browser = None
    try:
        wait_http(f"http://{LOOPBACK}:{web_port}/")
        proxy = urllib.parse.quote(f"rerun+http://{LOOPBACK}:{grpc_port}/proxy", safe="")
        url = f"http://{LOOPBACK}:{web_port}/?url={proxy}&renderer=webgl{fragment}"
        browser = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                    f"--remote-debugging-port={devtools_port}", f"--window-size={width},{height}",
                                    "about:blank"], start_new_session=True,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pages = json.loads(wait_http(f"http://{LOOPBACK}:{devtools_port}/json/list"))
        page = next(p for p in pages if p.get("type") == "page")
        from websockets.sync.client import connect

        with connect(page["webSocketDebuggerUrl"], max_size=None) as ws:
            tools = DevTools(ws)
            tools.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                       mobile=False)
            # the viewer follows the system's theme
            tools.call("Emulation.setEmulatedMedia", features=[{"name": "prefers-color-scheme", "value": theme}])
            tools.call("Page.navigate", url=url)
            time.sleep(wait)
            for x, y in clicks:
                tools.click(x, y)
                time.sleep(CLICK_SETTLE)
            png = base64.b64decode(tools.call("Page.captureScreenshot", format="png")["data"])
    finally:
        for proc in (browser, server):
            if proc is not None:
                stop(proc)
        shutil.rmtree(profile, ignore_errors=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    from io import BytesIO

    from PIL import Image

    Image.open(BytesIO(png)).convert("RGB").quantize(colors=PNG_COLOURS).save(out, optimize=True)
