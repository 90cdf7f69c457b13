"""`agc replay RECORD --hmi` in a real browser (Chromium through Playwright): the
record of a short `agc sim` run served read-only -- its recorded frames, telemetry and
route on the page, every vehicle control refused -- and its errors through CliRunner."""

from __future__ import annotations

import asyncio
import base64
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from click.testing import CliRunner

from ground.cli import cli
from ground.errors import AgcError
from ground.infra.record import read_record

from .conftest import FAST, SCREENSHOTS, HmiProcess, click_image, wait_for
from .test_hmi_mjpeg import MjpegReader, _wait
from .test_hmi_server import _viewer

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def sim_record(tmp_path_factory) -> Path:
    """The record of `agc sim` (the HMI tests' hovering scenario, 8 s, not paced)."""
    tmp = tmp_path_factory.mktemp("replay-hmi")
    (tmp / "fast.toml").write_text(FAST)
    out = tmp / "run"
    r = subprocess.run([sys.executable, "-m", "ground.cli", "sim", str(tmp / "fast.toml"),
                        "--duration", "8", "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return out / "record.mcap"


def replay_hmi(record: Path, *args: str) -> HmiProcess:
    """`agc replay RECORD --hmi 127.0.0.1:0 ...` running."""
    return HmiProcess([sys.executable, "-m", "ground.cli", "replay", str(record), "--hmi",
                       "127.0.0.1:0", *args], "agc replay --hmi", wait_s=60)


def test_replay_page_shows_the_recorded_frames_and_telemetry_read_only(browser, sim_record):
    rec = read_record(sim_record)
    recorded = {base64.b64decode(m["data"]) for _, m in rec.messages("/uav/camera")}
    phases = {m["phase"] for _, m in rec.messages("/session/phase")}
    assert len(recorded) >= 10
    rp = replay_hmi(sim_record, "--speed", "1")
    try:
        page = browser.new_context(viewport={"width": 1400, "height": 900}).new_page()
        page.goto(rp.url)
        page.wait_for_selector("#replaybar:not([hidden])", timeout=10000)
        wait_for(page, "agcStats.shown >= 2 && agcStats.frame.rc !== null && window.agcState "
                       "&& window.agcState.phase === 'track' && window.agcState.ugv.rates.tx_SETPOINT > 0",
                 30, "recorded frames with their markers, the tracking phase and the link rates "
                     "(from the second /session/links) on the page")
        # Pause: the replay's clock stands still (and the page with it, for the checks).
        page.click("#rp-play")
        wait_for(page, "window.agcState.replay && !window.agcState.replay.playing", 5, "paused")
        t0 = page.evaluate("window.agcState.t")
        shown = page.evaluate("agcStats.shown")
        page.wait_for_timeout(1000)
        assert page.evaluate("window.agcState.t") - t0 < 0.2
        assert page.evaluate("agcStats.shown") == shown
        # The telemetry panel shows the record's session: a recorded phase, the route.
        rows = dict(page.evaluate("[...document.querySelectorAll('#telemetry tr')]"
                                  ".map(r => [r.cells[0].textContent, r.cells[1].textContent])"))
        assert rows["phase"] in phases
        assert re.match(r"\d+/\d+ \(reached \d+\)", rows["waypoint"])
        assert rows["altitude"].endswith(" m") and rows["altitude"] != "—"
        # The links' health from /session/links: the recorded UGV link rates (SETPOINT at
        # about the loop's 50 Hz) and the UAV's mode and armed state.
        links = [m for _, m in rec.messages("/session/links")]
        assert len(links) >= 5 and links[-1]["uav"]["armed"] is True
        sp_rate = float(re.match(r"SETPOINT ([\d.]+)/s", rows["UGV link"]).group(1))
        assert 40 <= sp_rate <= 55, rows["UGV link"]
        assert rows["armed"] == "true" and "sim" in rows["UAV mode"]
        assert page.locator("#wplist li").count() == len(rec.meta["waypoints"])
        # The vehicle controls are disabled, and a click on the video sends nothing.
        assert page.locator("#estop").is_disabled() and page.locator("#take").is_disabled()
        assert all(page.locator(f"#buttons button[data-op={op}]").is_disabled()
                   for op in ("start", "stop", "land"))
        cam = rec.meta["camera"]
        click_image(page, cam["width"] / 2, cam["height"] / 3)
        page.keyboard.press("Space")
        assert not [s for s in page.evaluate("agcStats.sent") if s["type"] == "cmd"]
        page.screenshot(path=str(SCREENSHOTS / "hmi-replay.png"))
        # Play again: the clock and the frames move on.
        page.click("#rp-play")
        wait_for(page, f"window.agcState.t > {t0} + 0.5 && agcStats.shown > {shown}", 10,
                 "playing again")

        # The same frames over MJPEG, byte for byte the record's JPEGs (a client that
        # comes late gets the newest frame at once).
        reader = MjpegReader(rp.port)
        try:
            assert _wait(lambda: len(reader.parts) >= 1, 20)
        finally:
            reader.close()
        assert all(p in recorded for p in reader.parts)

        # A command sent to the replay's WebSocket anyway is refused, E-STOP included.
        replies: list = []
        stop = asyncio.Event()

        def client() -> None:
            async def go() -> None:
                asyncio.get_running_loop().call_later(2.0, stop.set)
                await _viewer(rp.port, [], stop, replies=replies,
                              send=[{"type": "take", "id": 1},
                                    {"type": "cmd", "op": "estop", "id": 2}])
            asyncio.run(go())

        t = threading.Thread(target=client)
        t.start()
        t.join(15)
        errors = {r["id"]: r["message"] for r in replies if r.get("type") == "error"}
        assert set(errors) == {1, 2} and all("replay" in m for m in errors.values())

        wait_for(page, "window.agcState.ended === true", 30, "the end of the record")
        assert "end of the record" in page.locator("#ended").text_content()
    finally:
        rc = rp.close()
    assert rc == 0, "\n".join(rp.lines)


@pytest.mark.parametrize("make,msg", [
    (lambda d: d / "missing", "no session record at"),
    (lambda d: _cut(d, 300), "holds no messages: nothing to replay"),
    (lambda d: _write(d, b"not an mcap file\n"), "is not a readable agc session record"),
])
def test_replay_hmi_bad_records_are_one_clear_error(tmp_path, sim_record, make, msg):
    global _SRC
    _SRC = sim_record
    r = CliRunner().invoke(cli, ["replay", str(make(tmp_path)), "--hmi", "127.0.0.1:0"])
    # An AgcError: `agc` prints it as one line and exits 2 (ground.cli.main); no server
    # was started, nothing was printed before it.
    assert isinstance(r.exception, AgcError), r.output
    assert msg in str(r.exception) and "\n" not in str(r.exception)
    assert "HMI:" not in r.output


def test_replay_hmi_with_fast_or_video_is_a_usage_error(sim_record):
    for extra in (["--fast"], ["--video", "x.mp4"]):
        r = CliRunner().invoke(cli, ["replay", str(sim_record), "--hmi", "0", *extra])
        assert r.exit_code == 2 and "--hmi plays the record in the browser" in r.output


_SRC: Path | None = None


def _cut(d: Path, n: int) -> Path:
    p = d / "cut.mcap"
    p.write_bytes(_SRC.read_bytes()[:n])
    return p


def _write(d: Path, data: bytes) -> Path:
    p = d / "bad.mcap"
    p.write_bytes(data)
    return p
