"""Headless Chromium, driven through the Chrome DevTools Protocol, for the HTML outputs.

Used by the browser tests and ``bench/bench_report.py`` to open ``report.html`` or
``replay.html`` offline (every host name fails to resolve), collect console errors,
evaluate scripts, move the mouse and take screenshots. The protocol runs over a
WebSocket (tornado's client, a dependency of MeshCat); WebGL renders with SwiftShader.

Example::

    with Chromium(find_chromium()) as page:
        page.open(Path("run/report.html").resolve().as_uri())
        page.wait_for("document.body.dataset.reportReady === '1'")
        png = page.screenshot()
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from types import TracebackType
from typing import Any

from sotseq.errors import SotseqError

__all__ = ["FLAGS", "Chromium", "find_chromium"]

#: Command-line flags of a reproducible, offline, headless Chromium.
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--mute-audio",
    # WebGL through the SwiftShader software renderer.
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    # Offline: every host name fails to resolve.
    "--host-resolver-rules=MAP * ~NOTFOUND",
    "--hide-scrollbars",
]


def find_chromium() -> str | None:
    """The Chromium binary: ``$SOTSEQ_CHROMIUM``, else the first of the usual names."""
    env = os.environ.get("SOTSEQ_CHROMIUM")
    if env:
        return shutil.which(env)
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


class Chromium:
    """One headless Chromium with one page, as a context manager.

    Console errors, uncaught exceptions and error log entries (e.g. a failed network
    request) of the page are collected in :attr:`errors`.
    """

    def __init__(
        self, executable: str, width: int = 1400, height: int = 1000, timeout: float = 60.0
    ) -> None:
        self.executable = executable
        self.width, self.height = width, height
        self.timeout = timeout
        self.errors: list[str] = []
        self._loop = asyncio.new_event_loop()
        self._profile = Path(tempfile.mkdtemp(prefix="sotseq-chromium-"))
        self._proc: subprocess.Popen[bytes] | None = None
        self._ws: Any = None
        self._session = ""
        self._next_id = 0
        self._events: list[dict[str, Any]] = []

    # -- lifecycle -------------------------------------------------------------------------
    def __enter__(self) -> Chromium:
        self._proc = subprocess.Popen(
            [
                self.executable,
                *FLAGS,
                f"--window-size={self.width},{self.height}",
                f"--user-data-dir={self._profile}",
                "--remote-debugging-port=0",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            self._loop.run_until_complete(self._connect())
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection, end the browser and remove its profile."""
        if self._ws is not None:
            with contextlib.suppress(Exception):
                self._ws.close()
            self._ws = None
        if self._proc is not None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=10)
            self._proc = None
        with contextlib.suppress(Exception):
            self._loop.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    async def _connect(self) -> None:
        from tornado.websocket import websocket_connect

        port_file = self._profile / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout
        while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
            if self._proc is not None and self._proc.poll() is not None:
                raise SotseqError(f"{self.executable} exited with {self._proc.returncode}")
            if time.monotonic() > deadline:
                raise SotseqError(f"{self.executable} did not open its DevTools port")
            await asyncio.sleep(0.05)
        port, path = port_file.read_text().split()[:2]
        self._ws = await websocket_connect(
            f"ws://127.0.0.1:{port}{path}", max_message_size=256 * 1024 * 1024
        )
        target = await self._call("Target.createTarget", {"url": "about:blank"}, session=False)
        attached = await self._call(
            "Target.attachToTarget", {"targetId": target["targetId"], "flatten": True}, False
        )
        self._session = attached["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            await self._call(f"{domain}.enable")
        await self._call(
            "Emulation.setDeviceMetricsOverride",
            {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False},
        )

    # -- protocol --------------------------------------------------------------------------
    async def _call(
        self, method: str, params: dict[str, Any] | None = None, session: bool = True
    ) -> dict[str, Any]:
        self._next_id += 1
        ident = self._next_id
        message: dict[str, Any] = {"id": ident, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = self._session
        await self._ws.write_message(json.dumps(message))
        while True:
            raw = await asyncio.wait_for(self._ws.read_message(), self.timeout)
            if raw is None:
                raise SotseqError("Chromium closed the DevTools connection")
            reply = json.loads(raw)
            if reply.get("id") == ident:
                if "error" in reply:
                    raise SotseqError(f"{method}: {reply['error'].get('message')}")
                return dict(reply.get("result", {}))
            if "method" in reply:
                self._on_event(reply)

    def _on_event(self, event: dict[str, Any]) -> None:
        self._events.append(event)
        method, params = event["method"], event.get("params", {})
        if method == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            text = details.get("exception", {}).get("description") or details.get("text", "")
            self.errors.append(f"exception: {text}")
        elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            args = [str(a.get("value", a.get("description", ""))) for a in params.get("args", [])]
            self.errors.append(f"console.{params['type']}: {' '.join(args)}")
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            self.errors.append(f"log ({entry.get('source')}): {entry.get('text')}")

    def call(self, method: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
        """Send one DevTools command to the page and return its result."""
        return self._loop.run_until_complete(self._call(method, params))

    # -- page ------------------------------------------------------------------------------
    def open(self, url: str) -> None:
        """Navigate to ``url`` and wait for its load event."""
        self._events.clear()
        self.call("Page.navigate", {"url": url})
        self._loop.run_until_complete(self._event("Page.loadEventFired"))

    async def _event(self, method: str) -> dict[str, Any]:
        """The first event ``method`` received (since the last :meth:`open`)."""
        while True:
            for event in self._events:
                if event["method"] == method:
                    return event
            raw = await asyncio.wait_for(self._ws.read_message(), self.timeout)
            if raw is None:
                raise SotseqError("Chromium closed the DevTools connection")
            reply = json.loads(raw)
            if "method" in reply:
                self._on_event(reply)

    def evaluate(self, expression: str) -> Any:
        """Value of a JavaScript expression in the page (awaited if it is a promise).

        Raises:
            SotseqError: The expression threw.
        """
        result = self.call(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": True},
        )
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            text = details.get("exception", {}).get("description") or details.get("text")
            raise SotseqError(f"{expression}: {text}")
        return result.get("result", {}).get("value")

    def wait_for(self, condition: str, timeout: float | None = None) -> None:
        """Wait until a JavaScript expression is true.

        Raises:
            SotseqError: Not true within ``timeout`` (default: the browser's timeout).
        """
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            with contextlib.suppress(SotseqError):  # the page may be navigating
                if self.evaluate(f"Boolean({condition})"):
                    return
            if time.monotonic() > deadline:
                raise SotseqError(f"timed out waiting for {condition}")
            time.sleep(0.05)

    def mouse(self, kind: str, x: float, y: float, buttons: int = 0) -> None:
        """A mouse event (``mouseMoved``, ``mousePressed``, ``mouseReleased``) at (x, y)."""
        params: dict[str, Any] = {"type": kind, "x": x, "y": y, "buttons": buttons}
        if kind != "mouseMoved" or buttons:
            params.update(button="left", clickCount=1)
        self.call("Input.dispatchMouseEvent", params)

    def drag(self, start: tuple[float, float], end: tuple[float, float], steps: int = 8) -> None:
        """Press the left button at ``start``, move to ``end`` and release it there."""
        self.mouse("mousePressed", *start, buttons=1)
        for k in range(1, steps + 1):
            s = k / steps
            x = start[0] + s * (end[0] - start[0])
            y = start[1] + s * (end[1] - start[1])
            self.mouse("mouseMoved", x, y, buttons=1)
        self.mouse("mouseReleased", *end)

    def screenshot(self, clip: dict[str, float] | None = None) -> bytes:
        """PNG of the viewport, or of ``clip`` (x, y, width, height in CSS pixels)."""
        params: dict[str, Any] = {"format": "png"}
        if clip is not None:
            params["clip"] = {**clip, "scale": 1}
        return base64.b64decode(self.call("Page.captureScreenshot", params)["data"])
