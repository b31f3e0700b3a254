"""Headless Chromium driven over the DevTools protocol (CDP) with the `websockets` package: open
a page with the network off, read console errors, evaluate JavaScript, take screenshots.

Debian's `chromium` (installed by .ci/run); tests skip where there is none.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import websockets

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def chromium_path() -> str | None:
    for name in CANDIDATES:
        p = shutil.which(name)
        if p:
            return p
    return None


class Chromium:
    """One headless browser and one page; every call bounded in time."""

    def __init__(self, exe: str, width: int = 1400, height: int = 1100) -> None:
        self.exe, self.width, self.height = exe, width, height
        self.profile = tempfile.mkdtemp(prefix="usvfleet-chromium-")
        self.proc: subprocess.Popen | None = None
        self.loop = asyncio.new_event_loop()
        self.ws: Any = None
        self._id = 0
        self.events: list[dict] = []

    def __enter__(self) -> Chromium:
        self.proc = subprocess.Popen(
            [self.exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--no-default-browser-check",
             "--disable-extensions", "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9", "--remote-debugging-port=0",
             f"--user-data-dir={self.profile}", f"--window-size={self.width},{self.height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
            # its singleton socket dir (org.chromium.Chromium.*) goes under the profile, removed with it, not left in /tmp
            env={**os.environ, "TMPDIR": self.profile},
        )
        port_file = Path(self.profile) / "DevToolsActivePort"
        end = time.time() + 30
        while not port_file.exists() or not port_file.read_text().strip():
            if time.time() > end or self.proc.poll() is not None:
                raise RuntimeError("chromium did not start its DevTools endpoint")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        self.loop.run_until_complete(self._attach(port))
        return self

    async def _attach(self, port: int) -> None:
        import urllib.request

        end = time.time() + 15
        while True:
            try:
                targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=2).read())
                page = next(t for t in targets if t.get("type") == "page")
                break
            except (OSError, StopIteration):
                if time.time() > end:
                    raise
                await asyncio.sleep(0.1)
        self.ws = await websockets.connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=10)
        for method in ("Page.enable", "Runtime.enable", "Log.enable", "Network.enable"):
            await self._call(method)
        await self._call("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height, deviceScaleFactor=1, mobile=False)
        await self._call("Network.emulateNetworkConditions", offline=True, latency=0, downloadThroughput=-1, uploadThroughput=-1)

    async def _call(self, method: str, timeout: float = 30, **params: Any) -> dict:
        self._id += 1
        my = self._id
        await self.ws.send(json.dumps({"id": my, "method": method, "params": params}))
        end = time.time() + timeout
        while True:
            msg = json.loads(await asyncio.wait_for(self.ws.recv(), timeout=max(0.1, end - time.time())))
            if msg.get("id") == my:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def call(self, method: str, **params: Any) -> dict:
        return self.loop.run_until_complete(self._call(method, **params))

    def evaluate(self, expr: str) -> Any:
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def open(self, url: str, ready: str = "window.__report !== undefined", timeout_s: float = 30) -> None:
        self.events.clear()
        self.call("Page.navigate", url=url)
        end = time.time() + timeout_s
        while not self.evaluate(f"document.readyState === 'complete' && ({ready})"):
            if time.time() > end:
                raise TimeoutError(f"{url}: not ready after {timeout_s} s")
            time.sleep(0.05)

    def pump(self, wall_s: float) -> None:
        """Let the page run (and collect its events) for ``wall_s``."""
        end = time.time() + wall_s
        while time.time() < end:
            self.evaluate("1")
            time.sleep(0.05)

    def errors(self) -> list[str]:
        """Console errors, uncaught exceptions and failed loads seen so far."""
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(p["exceptionDetails"].get("exception", {}).get("description") or p["exceptionDetails"].get("text", ""))
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(p["entry"].get("text", ""))
            elif m == "Network.loadingFailed":
                out.append(f"load failed: {p.get('errorText')}")
        return out

    def requests(self) -> list[str]:
        """URLs the page asked for (beyond the page itself)."""
        return [e["params"]["request"]["url"] for e in self.events if e.get("method") == "Network.requestWillBeSent"]

    def screenshot(self, dest: Path | None = None, clip: dict | None = None) -> bytes:
        params: dict[str, Any] = {"format": "png"}
        if clip is not None:
            params["clip"] = {**clip, "scale": 1}
        png = base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])
        if dest is not None:
            dest.write_bytes(png)
        return png

    def load_ms(self, url: str) -> float:
        """Navigation start → the page's first frame drawn (the end of its script), ms."""
        self.open(url)
        return float(self.evaluate("window.__report.readyAt"))

    def __exit__(self, *exc: object) -> None:
        try:
            if self.ws is not None:
                self.loop.run_until_complete(self.ws.close())
        except Exception:  # noqa: BLE001 - closing goes on
            pass
        self.loop.close()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        shutil.rmtree(self.profile, ignore_errors=True)
