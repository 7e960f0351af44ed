"""Open a report in headless Chromium and check it, over the Chrome DevTools Protocol (CDP).

Standard library only: Chromium is started with ``--remote-debugging-port=0``, the port is read
from ``DevToolsActivePort`` in its profile folder, the page target's WebSocket is opened with a
plain HTTP upgrade (RFC 6455: masked client frames, JSON text messages). The check collects
console errors (``Runtime.consoleAPICalled``), uncaught exceptions (``Runtime.exceptionThrown``)
and error log entries (``Log.entryAdded``: failed loads too), checks that every image loaded
(``complete && naturalWidth > 0``) and captures a PNG screenshot. Every wait has a timeout and
the browser is killed in a ``finally``.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import shutil
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import MotionpipeError

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
         "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage", "--no-default-browser-check",
         "--mute-audio", "--hide-scrollbars"]
_WS_GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455 section 1.3


class BrowserError(MotionpipeError):
    """Chromium could not be started or did not answer in time."""


def find_chromium() -> str | None:
    """The Chromium executable (``$MOTIONPIPE_CHROMIUM``, then the usual names on PATH), or None."""
    explicit = os.environ.get("MOTIONPIPE_CHROMIUM")
    if explicit:
        return explicit if os.access(explicit, os.X_OK) else None
    for name in CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


class WebSocket:
    """A minimal RFC 6455 client: text frames out (masked), text frames in, pings answered."""

    def __init__(self, url: str, timeout: float):
        assert url.startswith("ws://"), url
        hostport, _, path = url[len("ws://"):].partition("/")
        host, _, port = hostport.partition(":")
        self.sock = socket.create_connection((host, int(port or 80)), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
        self.sock.sendall(request.encode())
        self.buffer = b""
        while b"\r\n\r\n" not in self.buffer:
            self._fill()
        head, _, self.buffer = self.buffer.partition(b"\r\n\r\n")
        lines = head.decode("latin-1").split("\r\n")
        headers = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:])}
        accept = base64.b64encode(hashlib.sha1((key + _WS_GUID).encode()).digest()).decode()
        if " 101 " not in lines[0] + " " or headers.get("sec-websocket-accept") != accept:
            raise BrowserError(f"WebSocket upgrade to {url} refused: {lines[0]}")

    def _fill(self) -> None:
        chunk = self.sock.recv(1 << 16)
        if not chunk:
            raise BrowserError("the browser closed the DevTools connection")
        self.buffer += chunk

    def _take(self, n: int) -> bytes:
        while len(self.buffer) < n:
            self._fill()
        out, self.buffer = self.buffer[:n], self.buffer[n:]
        return out

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        n = len(payload)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(head + mask + masked)

    def send(self, text: str) -> None:
        self._send_frame(0x1, text.encode("utf-8"))

    def recv(self) -> str:
        """The next whole text message (continuation frames joined)."""
        parts: list[bytes] = []
        while True:
            b0, b1 = self._take(2)
            opcode, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._take(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._take(8))[0]
            mask = self._take(4) if b1 & 0x80 else None
            payload = self._take(n)
            if mask:
                payload = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
            if opcode == 0x8:
                raise BrowserError("the browser closed the DevTools connection")
            if opcode == 0x9:
                self._send_frame(0xA, payload)
                continue
            if opcode in (0x1, 0x2, 0x0):
                parts.append(payload)
                if b0 & 0x80:
                    return b"".join(parts).decode("utf-8")

    def close(self) -> None:
        try:
            self._send_frame(0x8, b"")
        except OSError:
            pass
        self.sock.close()


class DevTools:
    """CDP commands over one page target; events are kept in ``events`` as they arrive."""

    def __init__(self, ws: WebSocket):
        self.ws = ws
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def _message(self, deadline: float) -> dict[str, Any]:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        self.ws.sock.settimeout(left)
        try:
            return json.loads(self.ws.recv())
        except socket.timeout:
            raise TimeoutError from None

    def call(self, method: str, timeout: float = 30.0, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        msg_id = self.next_id
        self.ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        while True:
            try:
                msg = self._message(deadline)
            except TimeoutError:
                raise BrowserError(f"no answer to {method} within {timeout:g} s") from None
            if msg.get("id") == msg_id:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error'].get('message', msg['error'])}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def wait_event(self, method: str, timeout: float) -> dict[str, Any]:
        seen = next((e for e in self.events if e["method"] == method), None)
        deadline = time.monotonic() + timeout
        while seen is None:
            try:
                msg = self._message(deadline)
            except TimeoutError:
                raise BrowserError(f"no {method} within {timeout:g} s") from None
            if "method" in msg:
                self.events.append(msg)
                seen = msg if msg["method"] == method else None
        return seen

    def drain(self, seconds: float) -> None:
        """Collect the events that arrive during ``seconds``."""
        deadline = time.monotonic() + seconds
        while True:
            try:
                msg = self._message(deadline)
            except TimeoutError:
                return
            if "method" in msg:
                self.events.append(msg)


@dataclass
class PageCheck:
    """What the browser saw: errors, the images and their state, the screenshot written."""

    url: str
    console_errors: list[str] = field(default_factory=list)
    exceptions: list[str] = field(default_factory=list)
    log_errors: list[str] = field(default_factory=list)
    images: list[dict[str, Any]] = field(default_factory=list)
    title: str = ""
    screenshot: Path | None = None

    @property
    def broken_images(self) -> list[str]:
        return [str(i["src"]) for i in self.images if not (i["complete"] and i["width"] > 0)]

    @property
    def problems(self) -> list[str]:
        return ([f"console error: {m}" for m in self.console_errors] + [f"exception: {m}" for m in self.exceptions]
                + [f"log error: {m}" for m in self.log_errors] + [f"image not loaded: {s}" for s in self.broken_images])


def _wait_port(profile: Path, proc: subprocess.Popen, timeout: float) -> int:
    marker = profile / "DevToolsActivePort"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise BrowserError(f"chromium exited with code {proc.returncode} before it opened DevTools")
        if marker.exists():
            lines = marker.read_text().split()
            if lines and lines[0].isdigit():
                return int(lines[0])
        time.sleep(0.05)
    raise BrowserError(f"chromium did not write {marker} within {timeout:g} s")


def _page_socket(port: int, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=timeout) as resp:
                targets = json.loads(resp.read())
        except OSError:  # not listening yet
            targets = []
        pages = [t for t in targets if t.get("type") == "page" and t.get("webSocketDebuggerUrl")]
        if pages:
            return pages[0]["webSocketDebuggerUrl"]
        time.sleep(0.1)
    raise BrowserError(f"chromium on port {port} has no page target after {timeout:g} s")


def _text(args: list[dict[str, Any]]) -> str:
    return " ".join(str(a.get("value", a.get("description", a.get("type", "")))) for a in args)


_IMAGES_JS = ("JSON.stringify(Array.from(document.images).map(i => ({src: i.getAttribute('src'), "
              "complete: i.complete, width: i.naturalWidth, height: i.naturalHeight})))")


def check_page(page: Path, screenshot: Path | None = None, timeout: float = 60.0, width: int = 1280,
               height: int = 1000, executable: str | None = None) -> PageCheck:
    """Load ``page`` (a local HTML file) in headless Chromium; report errors and images; save a screenshot."""
    exe = executable or find_chromium()
    if exe is None:
        raise BrowserError("no Chromium found (install Debian's 'chromium' or set MOTIONPIPE_CHROMIUM)")
    url = Path(page).resolve().as_uri()
    result = PageCheck(url=url)
    with tempfile.TemporaryDirectory(prefix="motionpipe-chromium-") as profile:
        log = open(Path(profile) / "chromium.log", "wb")
        proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0",
                                 f"--window-size={width},{height}", "about:blank"],
                                stdin=subprocess.DEVNULL, stdout=log, stderr=log)
        ws = None
        try:
            port = _wait_port(Path(profile), proc, timeout)
            ws = WebSocket(_page_socket(port, timeout), timeout)
            cdp = DevTools(ws)
            for domain in ("Runtime", "Log", "Page"):
                cdp.call(f"{domain}.enable", timeout)
            cdp.call("Emulation.setDeviceMetricsOverride", timeout, width=width, height=height,
                     deviceScaleFactor=1, mobile=False)
            nav = cdp.call("Page.navigate", timeout, url=url)
            if nav.get("errorText"):
                raise BrowserError(f"cannot open {url}: {nav['errorText']}")
            cdp.wait_event("Page.loadEventFired", timeout)
            cdp.drain(0.5)
            value = cdp.call("Runtime.evaluate", timeout, expression=_IMAGES_JS, returnByValue=True)
            result.images = json.loads(value["result"]["value"])
            result.title = cdp.call("Runtime.evaluate", timeout, expression="document.title",
                                    returnByValue=True)["result"].get("value", "")
            if screenshot is not None:
                shot = cdp.call("Page.captureScreenshot", timeout, format="png")
                Path(screenshot).write_bytes(base64.b64decode(shot["data"]))
                result.screenshot = Path(screenshot)
            cdp.drain(0.2)
            for ev in cdp.events:
                p = ev.get("params", {})
                if ev["method"] == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                    result.console_errors.append(_text(p.get("args", [])))
                elif ev["method"] == "Runtime.exceptionThrown":
                    details = p.get("exceptionDetails", {})
                    result.exceptions.append(str(details.get("exception", {}).get("description", details.get("text"))))
                elif ev["method"] == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                    entry = p["entry"]
                    result.log_errors.append(f"{entry.get('text', '')} {entry.get('url', '')}".strip())
        finally:
            if ws is not None:
                ws.close()
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
            log.close()
    return result
