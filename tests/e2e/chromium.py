"""Debian's headless Chromium, attached over CDP: one start-up for the browser tests and the screenshot scripts.

Playwright's own ``launch`` adds flags and downloads nothing here, so the binary is started by hand
and Playwright connects to the port Chromium writes into its profile (see shared/BROWSER_TESTS.md).
"""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import tempfile
import time

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-unsafe-swiftshader", "--remote-debugging-port=0"]


def chromium_binary() -> str | None:
    """The Chromium on PATH, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Chromium:
    """A running headless Chromium with a Playwright browser connected to it; ``close()`` ends both.

    Raises (on construction):
        RuntimeError: no Chromium on PATH, or it did not start within ``start_timeout_s``.
    """

    def __init__(self, *, start_timeout_s: float = 30.0):
        from playwright.sync_api import sync_playwright

        binary = chromium_binary()
        if binary is None:
            raise RuntimeError("chromium is not installed (apt-get install -y chromium)")
        self.profile = tempfile.mkdtemp(prefix="nocs-e2e-")
        self.proc = subprocess.Popen([binary, *FLAGS, f"--user-data-dir={self.profile}", "about:blank"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = pathlib.Path(self.profile, "DevToolsActivePort")
        deadline = time.monotonic() + start_timeout_s
        while not (port_file.exists() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.proc.kill()
                shutil.rmtree(self.profile, ignore_errors=True)
                raise RuntimeError("chromium did not start (no DevToolsActivePort)")
            time.sleep(0.05)
        self.playwright = sync_playwright().start()
        self.browser = self.playwright.chromium.connect_over_cdp(
            f"http://127.0.0.1:{port_file.read_text().split()[0]}")

    def first_page(self, *, width: int, height: int):
        """The browser's first tab, at ``width`` x ``height``."""
        page = self.browser.contexts[0].pages[0]
        page.set_viewport_size({"width": width, "height": height})
        return page

    def close(self) -> None:
        self.browser.close()
        self.playwright.stop()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        shutil.rmtree(self.profile, ignore_errors=True)
