"""The web HMI in a real browser (Chromium through Playwright) on `agc sim --hmi`.

Everything is checked from outside the HMI: the ground point a click means is
recomputed from the simulator's truth (the UAV's true pose at the clicked frame and
the renderer's own projection), the UGV's motion from the truth poses, the wheels from
the firmware's TELEMETRY, the commands from the frames on the wire (all read back from
the run's record after the run).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ground.core.camera import CameraModel
from ground.infra.record import read_record
from ground.sim.render import uav_projection
from protocol import messages as pm
from protocol.codec import Decoder

from .conftest import SCREENSHOTS, click_image, wait_for

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


# ----------------------------------------------------------------------------- the record
def record(run):
    return read_record(run.out / "record.mcap")


def camera_of(rec) -> CameraModel:
    c = rec.meta["camera"]
    return CameraModel(c["fx"], c["fy"], c["cx"], c["cy"], c["width"], c["height"])


def truth_at(rec, t: float) -> dict:
    rows = rec.messages("/sim/truth")
    return min(rows, key=lambda r: abs(r[1]["t"] - t))[1]


def true_ground_point(rec, t_frame: float, u: float, v: float) -> np.ndarray:
    """The ground point (m, world) the renderer drew at pixel (u, v) of the frame of t_frame."""
    tr = truth_at(rec, t_frame)
    assert abs(tr["t"] - t_frame) < 1e-6, "no truth row for the clicked frame"
    p = uav_projection(camera_of(rec), tr["uav"], tr["uav_att"])
    g = np.linalg.solve(p[:, [0, 1, 3]], np.array([u, v, 1.0]))
    return g[:2] / g[2]


def wire_tx(rec) -> list[tuple[float, str, tuple]]:
    """(t, message name, wire values) of every frame the ground sent."""
    dec = Decoder()
    out = []
    for _, m in rec.messages("/ugv/wire"):
        if m["dir"] != "tx":
            continue
        data = bytes.fromhex(m["hex"])
        dec.feed(data)
        while (mid := dec.poll()) >= 0:
            n = dec.nfields or len(pm.MESSAGES[mid][1])
            out.append((m["t"], pm.NAMES[mid], tuple(dec.values[:n])))
    return out


def ugv_truth(rec) -> list[tuple[float, float, float]]:
    return [(m["t"], m["ugv"][0], m["ugv"][1]) for _, m in rec.messages("/sim/truth")]


def assert_stopped_after(rec, t_stop: float, settle_s: float = 0.3) -> None:
    """After t_stop (+ the wheels' lag) the firmware reports 0 and the UGV stands still."""
    tel = [m["fields"] for _, m in rec.messages("/ugv/telemetry")
           if m["name"] == "TELEMETRY" and m["t"] > t_stop + settle_s]
    assert len(tel) >= 3, "no TELEMETRY after the E-STOP"
    assert all(f["left"] == 0 and f["right"] == 0 for f in tel)
    assert all(f["state"] == pm.ST_ESTOP for f in tel)
    pts = [(x, y) for t, x, y in ugv_truth(rec) if t > t_stop + settle_s]
    assert len(pts) >= 10
    assert math.dist(pts[0], pts[-1]) < 0.005


def let_run(page, seconds: float) -> None:
    """Wait until the session's clock has advanced ``seconds``."""
    t = page.evaluate("window.agcState.t")
    wait_for(page, f"window.agcState.t > {t + seconds}", 10 + 3 * seconds, "the run going on")


def raw_ws(page, msgs: list[dict], query: str = "client=intruder") -> list[dict]:
    """Open a WebSocket of our own from the page (same origin), send ``msgs``, return
    the replies (ack/error) -- what a hand-made client gets, bypassing the page's UI."""
    return page.evaluate("""async ([msgs, query]) => {
        const ws = new WebSocket(`ws://${location.host}/ws?${query}`);
        const replies = [];
        ws.onmessage = (e) => { if (typeof e.data === 'string') { const m = JSON.parse(e.data);
                                  if (m.type === 'error' || m.type === 'ack') replies.push(m); } };
        await new Promise((r) => { ws.onopen = r; });
        for (const m of msgs) ws.send(JSON.stringify(m));
        const t0 = performance.now();
        while (replies.length < msgs.length && performance.now() - t0 < 3000)
            await new Promise((r) => setTimeout(r, 50));
        ws.close();
        return replies; }""", [msgs, query])


def take_control(page) -> None:
    page.click("#take")
    wait_for(page, "document.getElementById('control').textContent === 'you have control'",
             5, "control")


def open_hmi(browser, url: str, viewport=(1400, 900)):
    ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.errors = errors  # type: ignore[attr-defined]
    return page


# ----------------------------------------------------------------------------- tests
def test_click_drives_the_ugv_there_two_viewers_reload_and_space_bar_estop(browser, sim_hmi):
    run = sim_hmi("--no-route")
    a = open_hmi(browser, run.url)
    wait_for(a, "window.agcState && window.agcState.phase === 'track' && agcStats.shown > 5",
             20, "tracking and video")
    assert a.locator("#replaybar").is_hidden()      # a live session: no REPLAY banner
    take_control(a)
    cam_w, cam_h = a.evaluate("[agcStats.frame.w, agcStats.frame.h]")
    # A point about 0.9 m ahead of the nadir (image top = the UAV's nose), and left.
    u, v = cam_w / 2 - 60, cam_h / 2 - 100
    click_image(a, u, v)
    a.wait_for_selector("#confirm:not([hidden])", timeout=3000)
    a.screenshot(path=str(SCREENSHOTS / "hmi-confirm.png"))
    a.click("#confirm-yes")
    # The waypoint appears in the list and on the video.
    a.wait_for_selector("#wplist li.current", timeout=3000)
    wait_for(a, "agcStats.frame.route.length === 1 && agcStats.frame.route[0] !== null", 3,
             "the waypoint on the video")

    # A second browser: sees the same route and video; without control it cannot edit.
    b = open_hmi(browser, run.url)
    wait_for(b, "agcStats.shown > 3 && window.agcState && window.agcState.route.length === 1",
             10, "second viewer")
    # Each page reports what it drew; the server's state carries the slowest viewer's rate.
    wait_for(a, "window.agcState.control.viewers === 2 && window.agcState.control.slowest_fps > 0",
             10, "the viewers' own frame rates in the telemetry")
    click_image(b, u + 100, v)
    assert "take control" in b.locator("#msg").text_content()
    assert b.locator("#confirm:not([hidden])").count() == 0   # nothing to confirm: no control
    # A hand-made client that does not hold the seat is refused by the server too.
    frame = b.evaluate("agcStats.frame.index")
    replies = raw_ws(b, [{"type": "cmd", "op": "add", "frame": frame, "u": 10, "v": 10, "id": 1},
                         {"type": "cmd", "op": "stop", "id": 2}])
    assert [r["type"] for r in replies] == ["error", "error"]
    assert all("take control first" in r["message"] for r in replies)

    wait_for(a, "window.agcState.reached >= 1", 30, "the clicked waypoint reached")
    a.screenshot(path=str(SCREENSHOTS / "hmi-reached.png"))

    # B takes control over explicitly; A sees it lost it.
    b.on("dialog", lambda d: d.accept())
    take_control(b)
    wait_for(a, "document.getElementById('control').textContent === 'another viewer has control'",
             5, "A told it lost control")
    # B reloads during the run: it reconnects, keeps its seat, the run goes on.
    t_before = b.evaluate("window.agcState.t")
    b.reload()
    wait_for(b, "agcStats.shown > 3 && window.agcState && window.agcState.t > %f" % t_before, 10,
             "video after reload")
    wait_for(b, "document.getElementById('control').textContent === 'you have control'", 5,
             "control kept over the reload")
    assert b.evaluate("agcStats.connects") == 1

    # A second waypoint far enough to be driving, then the space bar.
    click_image(b, cam_w / 2 + 120, cam_h / 2 + 110)
    b.click("#confirm-yes")              # B's first waypoint: B is asked too
    wait_for(b, "window.agcState.route.length === 2 && agcStats.frame.route[1] !== null", 3,
             "second waypoint")
    wait_for(b, "(() => { const u = window.agcState.ugv;"
                " return Math.abs(u.left) > 0.05 || Math.abs(u.right) > 0.05; })()", 10, "driving")
    b.keyboard.press("Space")
    wait_for(b, "window.agcState.hold === 'estop' && window.agcState.ugv.state === 'e-stop'", 3,
             "E-STOP latched")
    wait_for(b, "window.agcState.ugv.left === 0 && window.agcState.ugv.right === 0", 3,
             "wheels at 0")
    b.screenshot(path=str(SCREENSHOTS / "hmi-estop.png"))
    let_run(b, 1.0)
    # Drag it somewhere else on the video (the UAV holds still now): moved, not added.
    before = b.evaluate("[window.agcState.route[1].x, window.agcState.route[1].y]")
    pu, pv = b.evaluate("agcStats.frame.route[1]")
    box = b.locator("#uav").bounding_box()
    sx, sy = box["width"] / cam_w, box["height"] / cam_h
    b.mouse.move(box["x"] + pu * sx, box["y"] + pv * sy)
    b.mouse.down()
    b.mouse.move(box["x"] + (pu - 60) * sx, box["y"] + (pv + 40) * sy, steps=5)
    b.mouse.up()
    wait_for(b, "(() => { const w = window.agcState.route[1];"
                f" return Math.hypot(w.x - {before[0]}, w.y - {before[1]}) > 0.2; }})()", 3,
             "the waypoint moved")
    assert b.evaluate("window.agcState.route.length") == 2
    # Right-click on the (current) waypoint deletes it.
    wait_for(b, "agcStats.frame.route.length === 2 && agcStats.frame.route[1] !== null", 3)
    pu, pv = b.evaluate("agcStats.frame.route[1]")
    click_image(b, pu, pv, button="right")
    wait_for(b, "window.agcState.route.length === 1", 3, "the waypoint deleted")
    b.click("#buttons button[data-op=stop]")
    assert run.wait_exit() == 0, "\n".join(run.lines[-15:])
    assert not a.errors and not b.errors

    rec = record(run)
    added = [m for _, m in rec.messages("/session/waypoint") if m["event"] == "added"]
    assert len(added) == 2
    events = [m["event"] for _, m in rec.messages("/session/waypoint")]
    assert "moved" in events and "deleted" in events
    src = added[0]["source"]
    # The click's ground point, recomputed from the truth: where the session put it.
    p = true_ground_point(rec, src["t_frame"], src["u"], src["v"])
    assert math.dist(p, (added[0]["x"], added[0]["y"])) < 0.03
    # The UGV drove there (truth, not the session's counters): from > 0.6 m away to
    # within the reach tolerance.
    truth = ugv_truth(rec)
    start = next((x, y) for t, x, y in truth if t >= added[0]["t"])
    assert math.dist(start, p) > 0.6
    reached = next(m for _, m in rec.messages("/session/waypoint") if m["event"] == "reached")
    at = min(truth, key=lambda r: abs(r[0] - reached["t"]))
    assert math.dist(at[1:], p) < 0.25 + 0.05
    # The second viewer's attempt without control never reached the session.
    assert {m["source"].get("client") for _, m in rec.messages("/session/operator")
            if m["op"] == "add"} == {added[0]["source"]["client"], added[1]["source"]["client"]}
    # Space bar: a latching STOP on the wire, then the wheels at 0 and the UGV still.
    estops = [t for t, name, vals in wire_tx(rec) if name == "STOP" and vals[0] == pm.STOP_ESTOP]
    assert estops
    assert_stopped_after(rec, estops[0])


def test_non_loopback_bind_needs_the_token_and_the_estop_button_stops_the_route(browser, sim_hmi):
    run = sim_hmi(addr="0.0.0.0:0")       # the scenario's own route, followed at once
    assert "?token=" in run.url
    # Only ever connected to through 127.0.0.1; first without the token.
    page = open_hmi(browser, run.local_url(with_token=False))
    wait_for(page, "window.agcState && window.agcState.phase === 'track'", 30, "tracking")
    assert page.locator("#take").is_disabled() and page.locator("#estop").is_disabled()
    assert "access token" in page.locator("#msg").text_content()
    # A hand-made client without the token: every command refused by the server.
    replies = raw_ws(page, [{"type": "take", "id": 1}, {"type": "cmd", "op": "estop", "id": 2},
                            {"type": "cmd", "op": "stop", "id": 3}])
    assert [r["type"] for r in replies] == ["error"] * 3
    assert all("access token" in r["message"] for r in replies)
    # A wrong token is no token.
    replies = raw_ws(page, [{"type": "cmd", "op": "estop", "id": 4}], "client=x&token=guess")
    assert [r["type"] for r in replies] == ["error"]
    page.screenshot(path=str(SCREENSHOTS / "hmi-no-token.png"))

    # With the token: E-STOP by the button, from a viewer that does not hold control.
    ok = open_hmi(browser, run.local_url(with_token=True))
    wait_for(ok, "agcStats.shown > 0 && (() => { const u = window.agcState.ugv;"
                 " return Math.abs(u.left) > 0.05 || Math.abs(u.right) > 0.05; })()", 15,
             "driving the route")
    ok.screenshot(path=str(SCREENSHOTS / "hmi-route.png"))
    assert page.evaluate("window.agcState.hold") is None   # nothing was taken from `page`
    ok.click("#estop")
    wait_for(ok, "window.agcState.hold === 'estop' && window.agcState.ugv.state === 'e-stop'",
             3, "E-STOP latched")
    let_run(ok, 1.0)
    take_control(ok)
    ok.click("#buttons button[data-op=stop]")
    assert run.wait_exit() == 0, "\n".join(run.lines[-15:])
    assert not page.errors and not ok.errors

    rec = record(run)
    ops = [(t, m["op"]) for t, m in rec.messages("/session/operator")]
    assert [op for _, op in ops] == ["estop", "stop"]
    estops = [t for t, name, vals in wire_tx(rec) if name == "STOP" and vals[0] == pm.STOP_ESTOP]
    assert estops and estops[0] >= ops[0][0] - 1e-6   # none before the authorised one
    # It was driving just before, and stopped after.
    tel = [m["fields"] for _, m in rec.messages("/ugv/telemetry")
           if m["name"] == "TELEMETRY" and estops[0] - 0.5 < m["t"] < estops[0]]
    assert any(abs(f["left"]) > 0.02 or abs(f["right"]) > 0.02 for f in tel)
    assert_stopped_after(rec, estops[0])
