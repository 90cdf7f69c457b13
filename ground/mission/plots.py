"""The paper's figures, drawn from a session record only (``ground.infra.record``).

``make_figures(record, out_dir)`` writes PNG files:

* ``trajectories.png`` -- UAV and UGV paths on the ground (ENU, m) with the
  waypoints (numbered, in order), the obstacles and the start positions;
* ``d_alpha.png`` -- d(t) and alpha(t) as sent to the UGV (and measured per frame),
  each new waypoint marked by a vertical line, L, the switching distance (the
  next waypoint is sent below it) and 0 as references (the paper's figures of the
  waypoint experiment);
* ``attitude.png`` -- UAV roll and pitch over time, reported and desired, and the
  altitude (the paper's pitch/roll figures);
* ``tracking.png`` -- the time-constant claim: log e_X = d cos(alpha) - L per
  waypoint with the fitted exponential and 1/K, and the UGV's offset from the image
  centre on the ground (simulator truth).

A record cut short (``RecordData.truncated``) gets a red "TRUNCATED record" title
on every figure with what was recovered, so it never passes for a complete run.
``draw_*`` return the matplotlib figures (for tests and other viewers), ``plot_*``
save them.  matplotlib is imported lazily with the Agg backend: no display is needed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ground.errors import AgcError
from ground.infra.record import RecordData, euler_from_quaternion, read_record, record_metrics


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _finish(fig, data: RecordData):
    """Lay the figure out; a truncated record says so above every figure."""
    if data.truncated:
        fig.suptitle(f"TRUNCATED record (the run did not end): {data.recovered()}",
                     color="tab:red", fontsize=10, fontweight="bold")
    fig.tight_layout()
    return fig


def _series(data: RecordData, topic: str, *keys: str) -> tuple[list[float], ...]:
    msgs = data.messages(topic)
    cols: list[list[Any]] = [[m[0] for m in msgs]]
    for k in keys:
        cols.append([(m[1].get(k) if m[1].get(k) is not None else math.nan) for m in msgs])
    return tuple(cols)


def _waypoint_times(data: RecordData) -> list[tuple[float, dict[str, Any]]]:
    """The moments a waypoint became the current one (the paper's operator clicks)."""
    return [(t, m) for t, m in data.messages("/session/waypoint") if m.get("event") == "current"]


def _mark_waypoints(ax, data: RecordData) -> None:
    for i, (t, wp) in enumerate(_waypoint_times(data)):
        ax.axvline(t, color="0.5", lw=0.8, ls=":", label="new waypoint" if i == 0 else None)


def _draw_obstacles(ax, obstacles: list[dict[str, Any]]) -> None:
    from matplotlib.patches import Circle, Polygon

    for i, ob in enumerate(obstacles):
        lab = "obstacles" if i == 0 else None
        if "r" in ob:
            ax.add_patch(Circle((ob["x"], ob["y"]), ob["r"], color="0.35", alpha=0.6, label=lab))
        elif "corners" in ob:
            ax.add_patch(Polygon(ob["corners"], closed=True, color="0.35", alpha=0.6, label=lab))


def draw_trajectories(data: RecordData):
    """The trajectories figure (matplotlib Figure): truth drawn over the estimate."""
    plt = _plt()
    from matplotlib.lines import Line2D

    meta = data.meta
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    truth = data.messages("/sim/truth")
    est = data.messages("/ugv/pose_estimate")
    if est:
        # Under the true track (zorder) and light, so the truth stays visible; the
        # legend gets a proxy of visible size (the dots themselves are tiny).
        ax.plot([m["pose"]["position"]["x"] for _, m in est],
                [m["pose"]["position"]["y"] for _, m in est], ".", color="tab:orange",
                ms=2.0, alpha=0.35, zorder=1, gid="ugv_estimate")
    if truth:
        ax.plot([m["uav"][0] for _, m in truth], [m["uav"][1] for _, m in truth],
                color="tab:blue", lw=1.2, zorder=3, label="UAV (nadir, truth)")
        ax.plot([m["ugv"][0] for _, m in truth], [m["ugv"][1] for _, m in truth],
                color="tab:red", lw=1.0, zorder=3, label="UGV (R_c, truth)", gid="ugv_truth")
    else:
        uav = data.messages("/uav/pose")
        ax.plot([m["pose"]["position"]["x"] for _, m in uav],
                [m["pose"]["position"]["y"] for _, m in uav], color="tab:blue", lw=1.2,
                zorder=3, label="UAV (reported)")
    if est:
        ax.add_line(Line2D([], [], ls="", marker="o", ms=5, color="tab:orange",
                           label="UGV (from the video)"))
    _draw_obstacles(ax, meta.get("obstacles", []))
    wps = meta.get("waypoints") or [[m["x"], m["y"]] for _, m in _waypoint_times(data)]
    if wps:
        ax.plot([w[0] for w in wps], [w[1] for w in wps], "k--", lw=0.7, alpha=0.6)
        ax.plot([w[0] for w in wps], [w[1] for w in wps], "kx", ms=8, mew=2, zorder=4,
                label="waypoints")
        for i, w in enumerate(wps):
            ax.annotate(str(i + 1), (w[0], w[1]), textcoords="offset points", xytext=(6, 6))
    if truth:
        ax.plot(*truth[0][1]["uav"][:2], "o", color="tab:blue", ms=7, zorder=4, label="UAV start")
        ax.plot(*truth[0][1]["ugv"][:2], "s", color="tab:red", ms=7, zorder=4, label="UGV start")
    ext = meta.get("extent")
    if ext:
        ax.set_xlim(ext[0], ext[2])
        ax.set_ylim(ext[1], ext[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title("Trajectories of the UAV and the UGV")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _finish(fig, data)


def plot_trajectories(data: RecordData, path: Path) -> Path:
    return _save(_plt(), draw_trajectories(data), path)


def draw_d_alpha(data: RecordData):
    """d(t) with L and the switching distance, alpha(t) (matplotlib Figure)."""
    plt = _plt()
    meta = data.meta
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    t, d, alpha = _series(data, "/ugv/setpoint", "d", "alpha")
    te, de, ae = _series(data, "/session/estimate", "d", "alpha")
    ax1.plot(te, de, ".", color="0.6", ms=1.5, label="measured (per frame)")
    ax1.plot(t, d, color="tab:blue", lw=1.2, label="sent to the UGV (DES, 50 Hz)")
    if "L" in meta:
        ax1.axhline(meta["L"], color="k", ls="--", lw=0.8, label=f"L = {meta['L']:.2f} m")
    if "reach_distance" in meta:
        # The next waypoint is sent once d has stayed below this (d itself tends to L).
        ax1.axhline(meta["reach_distance"], color="tab:red", ls="-.", lw=0.9,
                    label=f"switching distance = {meta['reach_distance']:.2f} m", gid="reach")
    _mark_waypoints(ax1, data)
    ax1.set_ylabel("d (m)")
    ax1.set_title("Distance d and steering angle alpha to the current waypoint")
    ax1.grid(True, alpha=0.3)
    ax1.legend(loc="upper right", fontsize=8)
    ax2.plot(te, [math.degrees(a) for a in ae], ".", color="0.6", ms=1.5)
    ax2.plot(t, [math.degrees(a) for a in alpha], color="tab:green", lw=1.2)
    ax2.axhline(0.0, color="k", ls="--", lw=0.8)
    _mark_waypoints(ax2, data)
    ax2.set_ylabel("alpha (deg)")
    ax2.set_xlabel("t (s)")
    ax2.grid(True, alpha=0.3)
    return _finish(fig, data)


def plot_d_alpha(data: RecordData, path: Path) -> Path:
    return _save(_plt(), draw_d_alpha(data), path)


def draw_attitude(data: RecordData):
    """UAV roll, pitch, altitude as reported by the UAV link, and desired (Figure)."""
    plt = _plt()
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    poses = data.messages("/uav/pose")
    tp = [t for t, _ in poses]
    eul = [euler_from_quaternion(m["pose"]["orientation"]) for _, m in poses]
    tc, rc, pc, zc = _series(data, "/uav/command", "roll", "pitch", "z")
    ax1.plot(tc, [math.degrees(v) for v in rc], color="0.6", lw=0.8, label="desired")
    ax1.plot(tp, [math.degrees(e[0]) for e in eul], color="tab:purple", lw=1.2, label="UAV (reported)")
    ax1.set_ylabel("roll (deg)")
    ax1.set_title("UAV roll, pitch and altitude")
    ax1.legend(loc="upper right", fontsize=8)
    ax2.plot(tc, [math.degrees(v) for v in pc], color="0.6", lw=0.8, label="desired")
    ax2.plot(tp, [math.degrees(e[1]) for e in eul], color="tab:brown", lw=1.2, label="UAV (reported)")
    ax2.set_ylabel("pitch (deg)")
    ax3.plot(tc, zc, color="0.6", lw=0.8, label="desired")
    ax3.plot(tp, [m["pose"]["position"]["z"] for _, m in poses], color="tab:cyan", lw=1.2,
             label="UAV (reported)")
    ax3.set_ylabel("altitude (m)")
    ax3.set_xlabel("t (s)")
    for ax in (ax1, ax2, ax3):
        _mark_waypoints(ax, data)
        ax.grid(True, alpha=0.3)
    return _finish(fig, data)


def plot_attitude(data: RecordData, path: Path) -> Path:
    return _save(_plt(), draw_attitude(data), path)


def draw_tracking(data: RecordData, metrics: dict[str, Any] | None = None):
    """log |e_X| with the tau fits, and the image offset (Figure).  The legends sit
    below their axes, so no tau label or curve is ever hidden under them."""
    plt = _plt()
    metrics = metrics if metrics is not None else record_metrics(data)
    meta = data.meta
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 8))
    t, ex = _series(data, "/ugv/setpoint", "e_x")
    ax1.semilogy(t, [abs(v) if v and math.isfinite(v) else math.nan for v in ex],
                 color="tab:blue", lw=1.0, label="|e_X| = |d cos(alpha) - L| (sent)")
    K = meta.get("K")
    for i, seg in enumerate(metrics.get("tau_segments", [])):
        if seg.get("tau") is None:
            continue
        t0, t1, e0, tau = seg["t0"], seg["t1"], seg["e0"], seg["tau"]
        n = 30
        ts = [t0 + (t1 - t0) * k / n for k in range(n + 1)]
        ax1.semilogy(ts, [e0 * math.exp(-(x - t0) / tau) for x in ts], color="tab:red",
                     lw=2.0, alpha=0.7, label="fit (unsaturated part)" if i == 0 else None)
        ax1.annotate(f"tau={tau:.1f}s", (t0, e0), fontsize=7, color="tab:red",
                     textcoords="offset points", xytext=(0, 6), gid="tau_label")
    _mark_waypoints(ax1, data)
    title = "Exponential decay of e_X after each waypoint"
    if K:
        title += f" (1/K = {1 / K:.1f} s)"
    ax1.set_title(title)
    ax1.set_ylabel("|e_X| (m)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=3, fontsize=8)
    truth = data.messages("/sim/truth")
    if truth:
        tt = [x for x, _ in truth]
        ax2.plot(tt, [m["offset_m"] if m.get("offset_m") is not None else math.nan
                      for _, m in truth], color="tab:red", lw=1.0,
                 label="UGV offset from the image centre, on the ground")
        ax2.plot(tt, [m["offset_nadir_m"] for _, m in truth], color="tab:blue", lw=0.8,
                 alpha=0.7, label="UGV offset from the UAV's nadir")
        lost = [x for x, m in truth if not m["in_view"]]
        if lost:
            ax2.plot(lost, [0.0] * len(lost), "|", color="k", ms=8, label="UGV out of view")
        ax2.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, fontsize=8)
    ax2.set_ylabel("offset (m)")
    ax2.set_xlabel("t (s)")
    ax2.grid(True, alpha=0.3)
    return _finish(fig, data)


def plot_tracking(data: RecordData, path: Path, metrics: dict[str, Any] | None = None) -> Path:
    return _save(_plt(), draw_tracking(data, metrics), path)


def make_figures(record: RecordData | str | Path, out_dir: str | Path) -> list[Path]:
    """Write every figure of a record into ``out_dir``; return the PNG paths.

    A folder that cannot be made or written (``/proc/x``, read-only, full disk) is one
    AgcError naming it; the record itself is only read, never touched.
    """
    data = record if isinstance(record, RecordData) else read_record(record)
    out = Path(out_dir)
    metrics = record_metrics(data)
    try:
        out.mkdir(parents=True, exist_ok=True)
        return [
            plot_trajectories(data, out / "trajectories.png"),
            plot_d_alpha(data, out / "d_alpha.png"),
            plot_attitude(data, out / "attitude.png"),
            plot_tracking(data, out / "tracking.png", metrics),
        ]
    except OSError as exc:
        _plt().close("all")
        raise AgcError(f"cannot write the figures into {out}: {exc.strerror or exc}; "
                       "choose another --out folder") from exc
