"""Headless Chromium (Debian's ``chromium`` package) driven over the DevTools protocol
with aiohttp's websocket client: navigate, evaluate JavaScript, take screenshots
(``crowdtrack bench view`` and tests/test_view.py)."""

from __future__ import annotations

import asyncio
import base64
import json
import shutil
import subprocess
import time
from pathlib import Path

from crowdtrack.errors import InputError

__all__ = ["Browser", "chromium"]


def chromium() -> str | None:
    """The Chromium binary, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """One headless Chromium with one page; a context manager."""

    def __init__(self, tmp: Path, width: int = 1300, height: int = 800) -> None:
        from crowdtrack.net.session import free_port

        self.tmp, self.size = tmp, (width, height)
        self.port = free_port()
        self.loop = asyncio.new_event_loop()
        self._id = 0

    def __enter__(self) -> Browser:
        binary = chromium()
        if not binary:
            raise InputError("no chromium on this machine: apt-get install chromium "
                             "(Debian's package; scripts/test installs it)")
        self.log = (self.tmp / "chromium.log").open("w")
        self.proc = subprocess.Popen(
            [binary, "--headless=new", "--no-sandbox", "--disable-gpu",
             "--disable-dev-shm-usage", "--no-first-run", "--mute-audio",
             f"--remote-debugging-port={self.port}", f"--user-data-dir={self.tmp / 'chrome'}",
             f"--window-size={self.size[0]},{self.size[1]}", "about:blank"],
            stdout=self.log, stderr=subprocess.STDOUT)
        self.loop.run_until_complete(self._connect())
        return self

    async def _connect(self) -> None:
        import aiohttp

        self.http = aiohttp.ClientSession()
        deadline = time.monotonic() + 60
        while True:
            try:
                async with self.http.get(f"http://127.0.0.1:{self.port}/json/list") as r:
                    pages = [p for p in await r.json() if p.get("type") == "page"]
                if pages:
                    break
            except aiohttp.ClientError:
                pass
            assert self.proc.poll() is None, "chromium exited; see chromium.log"
            assert time.monotonic() < deadline, "chromium's DevTools never answered"
            await asyncio.sleep(0.1)
        self.ws = await self.http.ws_connect(pages[0]["webSocketDebuggerUrl"], max_msg_size=0)

    def __exit__(self, *exc) -> None:
        async def close():
            await self.ws.close()
            await self.http.close()

        self.loop.run_until_complete(close())
        self.loop.close()
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
        self.log.close()

    def call(self, method: str, timeout: float = 30.0, **params) -> dict:
        """One DevTools command; its result (events in between are skipped)."""
        self._id += 1
        mine = self._id

        async def go():
            await self.ws.send_str(json.dumps({"id": mine, "method": method, "params": params}))
            while True:
                msg = json.loads((await self.ws.receive(timeout)).data)
                if msg.get("id") == mine:
                    if "error" in msg:
                        raise AssertionError(f"{method}: {msg['error']}")
                    return msg["result"]

        return self.loop.run_until_complete(go())

    def goto(self, url: str) -> None:
        self.call("Page.enable")
        self.call("Page.navigate", url=url)

    def js(self, expression: str):
        """The value of ``expression`` in the page (promises awaited)."""
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                      awaitPromise=True)
        if "exceptionDetails" in r:
            raise AssertionError(f"{expression[:80]}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait(self, expression: str, timeout: float = 60.0):
        """Poll ``expression`` until it is truthy; its value (AssertionError at the
        deadline)."""
        deadline = time.monotonic() + timeout
        while True:
            v = self.js(expression)
            if v:
                return v
            assert time.monotonic() < deadline, f"never true: {expression}"
            time.sleep(0.1)

    def screenshot(self, path: Path) -> Path:
        data = self.call("Page.captureScreenshot", format="png")["data"]
        path.write_bytes(base64.b64decode(data))
        return path
