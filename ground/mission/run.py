"""A real session (``agc run``): the session loop on a real video, UGV radio and UAV.

``RealRun(...)`` opens the edges in order -- settings, the video (``CaptureVideo``:
its own thread, the newest frame kept, each stamped with its capture time = arrival
on the session clock minus ``[video] latency_s``), the UGV link (any pyserial URL),
the UAV link (``"none"``: ``FixedCameraLink``, a hand-held or mast-mounted camera and
no UAV; otherwise a pymavlink connection string) -- and closes them in reverse,
whatever happened.  ``check()`` runs the pre-flight checklist
(``ground.mission.preflight``) and moves nothing; ``run(out_dir)`` runs it, refuses to
start on any failure (``PreflightFailed``, with the reasons), then runs
``ground.mission.session.Session`` with the wall clock until the route is done, the
duration limit, the video's end, Ctrl-C, a lost link or any error -- each ending in
the session's orderly stop (STOP to the UGV, hold to the UAV, the record closed with
its summary) before the error, if any, goes on.

The route: a ``ground.mission.waypoints.Route`` (``--waypoints FILE``), whose points
are metres east/north from the UGV's start.  The pre-flight check measures where the
UGV stands in the session's world frame (ENU from the UAV's position and yaw; without
GPS, east/north of the UAV's take-off point by its compass yaw; with ``--uav none``
the camera's level frame, x towards the image's top edge) and the route is placed
there; the session is told that start too (``SessionConfig.ugv_start``), which is
what places a UAV without GPS until its video has set up the ground frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ground.errors import AgcError, ConfigError
from ground.mission.preflight import (Checklist, PreflightFailed, check_calibration, check_colors,
                                      check_route, check_uav, check_ugv, check_video, ugv_start,
                                      watch_video)
from ground.mission.settings import SessionSettings, load_session_settings, session_config

NO_UAV = "none"


def open_uav_link(conn: str, settings: SessionSettings, clock: Any):
    """The UAV link of ``conn``: ``"none"`` (a fixed camera) or a pymavlink connection
    string (``ground.links.mavlink.MavlinkUavLink``, its samples stamped on ``clock``,
    the session's), with the ``[uav]`` output and GPS settings."""
    from ground.links.uav import FixedCameraLink

    if conn.strip().lower() == NO_UAV:
        return FixedCameraLink(settings.video.fixed_height)
    from ground.links.mavlink import MavlinkUavLink

    u = settings.uav
    return MavlinkUavLink(conn.strip(), clock=clock, output=u.output, gps_denied=u.gps_denied)


@dataclass
class RunResult:
    """What ``RealRun.run`` did: the checklist, the session's result, the record."""

    checklist: Checklist
    result: Any
    record_path: Path


SIGNED_MIN_BAUD = 19200  # the slowest radio a signed 50 Hz SETPOINT stream fits


class RealRun:
    """See the module docstring.  A context manager; ``close()`` releases every edge."""

    def __init__(self, video: str, ugv: str, uav: str = NO_UAV, *, route: Any = None,
                 camera_path: str | None = None, colors_path: str | None = None,
                 config_path: str | None = None, echo: Callable[[str], None] = print,
                 key: bytes | None = None):
        from ground.links.ugv import open_ugv_link
        from ground.mission.session import CaptureVideo, WallClock

        self.echo = echo
        self.settings = load_session_settings(config_path)
        self.camera_path, self.colors_path = camera_path, colors_path
        self.route = route
        self.waypoints: list[tuple[float, float]] | None = None
        self.video_source, self.ugv_url, self.uav_conn = video, ugv, uav
        self.clock = WallClock()
        self.video = self.ugv = self.uav = None
        # A link that cannot be opened is a failed checklist item (with the others still
        # checked), not an error before the checklist.
        self.link_errors: dict[str, AgcError] = {}
        try:
            self.video = CaptureVideo(video, self.clock, self.settings.video.latency_s)
            baud = self.settings.ugv.baud
            if key is not None and baud < SIGNED_MIN_BAUD:
                # Signed SETPOINTs at 50 Hz fill 130 % of a 9600 Bd line (SPEC section 5):
                # a signed link never runs below 19200, which `agc flash --key` also sets.
                echo(f"signed link: the UGV radio at {SIGNED_MIN_BAUD} Bd, not {baud}")
                baud = SIGNED_MIN_BAUD
            try:
                self.ugv = open_ugv_link(ugv, baud)
                if key is not None:
                    self.ugv.use_key(key)
            except AgcError as exc:
                self.link_errors["UGV"] = exc
            try:
                self.uav = open_uav_link(uav, self.settings, self.clock)
            except AgcError as exc:
                self.link_errors["UAV"] = exc
        except BaseException:
            self.close()
            raise
        self.checklist: Checklist | None = None
        self.colors = None
        self.ugv_start: tuple[float, float] | None = None

    @staticmethod
    def _tracker(colors: Any):
        from ground.vision import make_tracker

        return make_tracker("color", colors)

    def check(self, need_route: bool = True) -> Checklist:
        """The pre-flight checklist (printed through ``echo``); moves nothing.
        ``need_route``: a missing route is a failure (else the item is left out)."""
        cl = Checklist()
        self.echo("pre-flight check")
        frames = watch_video(self.video, self.clock, self.settings.video.check_s,
                             poll=self.uav.poll if self.uav is not None else None)
        check_video(cl, self.video_source, frames)
        check_calibration(cl, self.camera_path)
        self.colors, seen = check_colors(cl, self.colors_path, self._tracker, frames)
        for name, edge, check in (("UGV", self.ugv, check_ugv), ("UAV", self.uav, check_uav)):
            if edge is None:
                cl.add(name, False, str(self.link_errors[name]))
            else:
                check(cl, edge)
        if self.route is not None or need_route:
            start = ugv_start(seen, cl.camera, self.settings.ugv.marker_spacing, self.uav) \
                if cl.camera is not None and self.uav is not None else None
            self.waypoints = check_route(cl, self.route, start)
            self.ugv_start = start
        for line in cl.lines():
            self.echo(line)
        self.checklist = cl
        return cl

    def run(self, out_dir: str | Path, on_tick: Callable[[Any, float], None] | None = None,
            record: Any = None, attach: Callable[[Any], None] | None = None,
            open_route: bool = False) -> RunResult:
        """Check, then run the session; the record goes to ``out_dir/record.mcap``.

        ``attach(session)`` is called once the session exists, before it starts (the
        HMI hooks itself in there); ``open_route``: the route may be empty and grows
        with the operator's waypoints (the HMI), the UGV waiting at its end."""
        from ground.infra.record import Recorder
        from ground.mission.session import Session

        cl = self.check(need_route=not open_route)
        if not cl.ok:
            reasons = "; ".join(f"{c.name}: {c.detail}" for c in cl.failures())
            raise PreflightFailed(f"pre-flight check failed, nothing was moved: {reasons}")
        cfg = session_config(self.settings, cl.camera, self.waypoints or [], image_hz=2.0,
                             open_route=open_route, ugv_start=self.ugv_start)
        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot create the output folder {out}: {exc.strerror}") from None
        path = out / "record.mcap"
        rec = record if record is not None else Recorder(path, overwrite=False)
        meta = {"mode": "real", "video": self.video_source, "ugv": self.ugv_url,
                "uav": self.uav_conn, "settings": self.settings.source or None,
                "checklist": cl.as_dict(), "fps": cl.fps}
        try:
            session = Session(cfg, self.video, self._tracker(self.colors), self.ugv, self.uav,
                              self.clock, record=rec, on_tick=on_tick, meta=meta)
            if attach is not None:
                attach(session)
        except BaseException:
            rec.close({"reason": "could not start the session"})
            raise
        try:
            result = session.run()  # the orderly stop and the record's close, whatever happens
        finally:
            self._hold_uav()
        return RunResult(cl, result, path)

    def _hold_uav(self) -> None:
        """After the session: the vehicle is switched to its hold mode (ArduCopter ALT_HOLD
        when flown without a position, else LOITER; PX4 AUTO.LOITER: ``MavlinkUavLink.action``)
        rather than left in the guided mode with no more targets, where only the
        autopilot's own guided timeout would catch it.  Tried even after an error."""
        uav = self.uav
        if uav is None or not uav.flies or not hasattr(uav, "action"):
            return
        if getattr(uav, "_released", False):
            # The session already handed the vehicle over (its end_action, a failsafe's
            # land/rtl, or a pilot who took over): switching modes now would undo that.
            return
        try:
            uav.action("hold", self.clock.now())
            self.echo(f"UAV: holding ({uav.mode})")
        except Exception as exc:  # noqa: BLE001 - report it, do not mask the session's outcome
            self.echo(f"UAV: could not switch to its hold mode: {exc}; take over with the RC")

    def close(self) -> None:
        errors: list[BaseException] = []
        for edge in (self.video, self.ugv, self.uav):
            if edge is None:
                continue
            try:
                edge.close()
            except Exception as exc:  # noqa: BLE001 - close the others first
                errors.append(exc)
        self.video = self.ugv = self.uav = None
        if errors and not isinstance(errors[0], AgcError):
            raise errors[0]

    def __enter__(self) -> "RealRun":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
