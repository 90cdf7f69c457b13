"""Helpers for the HMI tests: `agc sim --hmi` as a subprocess, Chromium via Playwright.

The browser is Debian's /usr/bin/chromium (installed with apt-get by tools/test.sh, the
README's test command), driven by Playwright for Python; Playwright's own browser download
is never used.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.sigint import sigint_default

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SCREENSHOTS = Path(os.environ.get("AGC_SCREENSHOTS", "/work/brief/screenshots"))

# A test scenario: the paper's world, the UAV already hovering (no take-off to wait
# for) and a quicker law (K = 0.5 /s: a 1 m leg in a few seconds instead of 20).
FAST = """extends = "short"
name = "hmi-test"
[uav]
start_z = 3.0
[gains]
K = 0.5
[limits]
takeoff_s = 0.5
"""


@pytest.fixture(scope="session")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: run tools/test.sh (the README's test command), "
                    "which installs it")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class HmiProcess:
    """An agc command serving the HMI (``cmd``), its output gathered in ``lines`` and the
    URL it printed in ``url``; ``what`` names it in the errors."""

    def __init__(self, cmd: list[str], what: str, wait_s: float = 30.0):
        self.what = what
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, preexec_fn=sigint_default)
        self.lines: list[str] = []
        self.url = ""
        got = threading.Event()

        def pump() -> None:
            for line in self.proc.stdout:
                self.lines.append(line.rstrip())
                m = re.match(r"HMI: (http://\S+)", line)
                if m and not self.url:
                    self.url = m.group(1)
                    got.set()
            got.set()

        self._pump = threading.Thread(target=pump, daemon=True)
        self._pump.start()
        if not got.wait(wait_s) or not self.url:
            self.proc.kill()
            raise AssertionError(f"{what} printed no URL:\n" + "\n".join(self.lines))

    def local_url(self, with_token: bool = True) -> str:
        """The URL through 127.0.0.1 (the server may be bound to 0.0.0.0)."""
        url = re.sub(r"^http://[^/]+", f"http://127.0.0.1:{self.port}", self.url)
        return url if with_token else url.split("?", 1)[0]

    @property
    def port(self) -> int:
        return int(re.match(r"http://(?:\[[^\]]+\]|[^:/]+):(\d+)", self.url).group(1))

    def wait_exit(self, timeout: float = 40.0) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.close()
            raise AssertionError(f"{self.what} did not end:\n" + "\n".join(self.lines[-20:]))

    def close(self) -> int:
        """Ctrl-C (SIGINT) it, as a user stops it; its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


class SimHmi(HmiProcess):
    """`agc sim SCENARIO --hmi ADDR ...` running; ``url`` as printed; ``out`` its folder."""

    def __init__(self, tmp: Path, *args: str, addr: str = "127.0.0.1:0", scenario: str | None = None):
        self.out = tmp / "run"
        if scenario is None:
            scenario = str(tmp / "fast.toml")
            Path(scenario).write_text(FAST)
        super().__init__([sys.executable, "-m", "ground.cli", "sim", scenario, "--hmi", addr,
                          "--out", str(self.out), *args], "agc sim --hmi")


@pytest.fixture
def sim_hmi(tmp_path):
    runs: list[SimHmi] = []

    def start(*args: str, **kw) -> SimHmi:
        r = SimHmi(tmp_path, *args, **kw)
        runs.append(r)
        return r

    yield start
    for r in runs:
        r.close()


def wait_for(page, js: str, timeout_s: float = 20.0, what: str = ""):
    """Poll ``js`` in the page until it is truthy; its value."""
    deadline = time.monotonic() + timeout_s
    while True:
        v = page.evaluate(js)
        if v:
            return v
        if time.monotonic() > deadline:
            state = page.evaluate("JSON.stringify([document.getElementById('msg').textContent, "
                                  "agcStats.errors, agcStats.sent.slice(-3), window.agcState || null])")
            raise AssertionError(f"timed out waiting for {what or js}; page: {state}")
        time.sleep(0.1)


def click_image(page, u: float, v: float, button: str = "left") -> None:
    """Click the UAV video at image pixel (u, v)."""
    box = page.locator("#uav").bounding_box()
    w, h = page.evaluate("[document.getElementById('uav').width, document.getElementById('uav').height]")
    page.mouse.click(box["x"] + u * box["width"] / w, box["y"] + v * box["height"] / h, button=button)
