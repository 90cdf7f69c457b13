"""Fault campaigns and parameter sweeps: many simulated sessions, one table of outcomes.

A campaign file (TOML) names a scenario, the seeds, and the faults to inject::

    scenario = "short"          # built-in name or a scenario file
    seeds = [0, 1]
    uav_link = "sim"            # or "mavlink"; UAV faults always fly through MAVLink
    mode = "sil"                # radio faults always run the real firmware (sil)
    duration_s = 40.0           # optional: cap each run
    mavlink_duration_s = 90.0   # optional: the cap of the runs through MAVLink (longer:
                                # the link's start-up and the sensing errors slow them)
    baseline = true             # also run each seed with no fault

    [[fault]]
    name = "dropout 1 s"        # optional; a description is made from the fields
    kind = "dropout"            # see ground.sim.faults.KINDS
    at_s = 12.0
    duration_s = 1.0            # "inf" (the TOML float inf) = for good

Every (fault, seed) pair is one task: a plain dict, run by ``run_task`` in a fresh
``SimRig`` with the fault wired in (``ground.sim.faults``).  A task is a pure function
of its fields -- the simulation is lockstep and seeded -- so the table is the same
whichever engine runs it: ``engine="process"`` (a local process pool, the default) or
``engine="dask"`` (``dask.distributed``'s ``Client`` on an existing scheduler address,
or a ``LocalCluster`` when the address is ``"local"``).  Only what ``comparable``
leaves out differs (wall time, paths, the record's message count).

Each row says, judged from outside the firmware (the genuine frames and the board's
wheel outputs; see ``ground.sim.faults.Judge``): how many wheel outputs moved on a
command the ground never sent (``wrong_motion_events``, must be 0), the oldest command
the wheels ran on, the time from the fault to both wheels at 0, whether the session
recovered (finished its route) or stopped cleanly (stopped with a reason, wheels at 0),
and whether its record reads back whole with the ``mcap`` reader.

``agc sweep`` uses the same engines for a grid of scenario settings (``sweep_tasks``).
"""

from __future__ import annotations

import itertools
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, fields
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Callable, Iterable

from ground.errors import AgcError, ConfigError
from ground.sim.faults import KINDS, Fault, Outcome

ENGINES = ("process", "dask")
DEFAULT_CAMPAIGN = Path(__file__).with_name("campaigns") / "default.toml"
_FAULT_KEYS = {f.name for f in fields(Fault)} | {"name"}
MAVLINK_BASELINE = "no fault (via MAVLink)"


@dataclass
class CampaignSpec:
    """A campaign file, checked (see the module docstring)."""

    scenario: str
    faults: list[tuple[str, Fault]]
    seeds: list[int] = field(default_factory=lambda: [0])
    mode: str = "sil"
    duration_s: float | None = None
    baseline: bool = True
    source: str = "<spec>"
    uav_link: str = "sim"
    mavlink_duration_s: float | None = None

    def tasks(self, out_dir: str | Path | None = None) -> list[dict[str, Any]]:
        """One plain, picklable task per (fault, seed): what ``run_task`` takes."""
        runs: list[tuple[str, Fault, str | None]] = \
            [("no fault", Fault(), None)] if self.baseline else []
        if self.baseline and self.uav_link != "mavlink" and any(f.uav for _, f in self.faults):
            # The UAV faults fly through MAVLink with its sensing errors: their own
            # reference run, so what a fault costs is told apart from what the errors cost.
            runs.append((MAVLINK_BASELINE, Fault(), "mavlink"))
        runs += [(name, fault, None) for name, fault in self.faults]
        out = []
        for (name, fault, link), seed in itertools.product(runs, self.seeds):
            # Radio faults concern the firmware: they always run it (sil); the others
            # may use the in-process board when the spec asks for the faster mode.
            mode = "sil" if fault.radio else self.mode
            # UAV faults act on the simulated MAVLink vehicle: those runs fly through it.
            uav = link or ("mavlink" if fault.uav else self.uav_link)
            task = {"name": name, "fault": asdict(fault), "seed": int(seed), "mode": mode,
                    "uav_link": uav,
                    "scenario": self.scenario,
                    "duration_s": (self.mavlink_duration_s or self.duration_s) if uav == "mavlink"
                    else self.duration_s,
                    "index": len(out)}
            if out_dir is not None:
                task["out"] = str(Path(out_dir) / f"{len(out):03d}-{_slug(name)}-s{seed}")
            out.append(task)
        return out


def select_tasks(tasks: list[dict[str, Any]], only: Iterable[str]) -> list[dict[str, Any]]:
    """The tasks whose name contains one of ``only`` (case-insensitive); all when empty.
    Nothing matching is one ``ConfigError`` listing the names there are."""
    keys = [k.lower() for k in only]
    if not keys:
        return tasks
    picked = [t for t in tasks if any(k in t["name"].lower() for k in keys)]
    if not picked:
        names = sorted({t["name"] for t in tasks})
        raise ConfigError(f"no run of the campaign is named like {', '.join(map(repr, only))}: "
                          f"the runs are {'; '.join(names)}")
    return picked


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name.lower()).strip("-")[:40] or "run"


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and check a campaign file; a bad one is one ``ConfigError`` naming the key."""
    from ground.infra.tomlfile import read_toml

    p = Path(path)
    data, _ = read_toml(p, "campaign", "write one as shown in `agc campaign --help`")
    return campaign_from_dict(data, source=str(p))


def campaign_from_dict(data: dict[str, Any], source: str = "<spec>") -> CampaignSpec:
    def bad(msg: str) -> ConfigError:
        return ConfigError(f"{source}: {msg}")

    known = {"scenario", "seeds", "mode", "duration_s", "mavlink_duration_s", "baseline", "fault",
             "uav_link"}
    for k in data:
        if k not in known:
            raise bad(f"unknown key {k!r}: the campaign keys are {', '.join(sorted(known))}")
    scenario = data.get("scenario", "short")
    if not isinstance(scenario, str):
        raise bad("scenario must be a built-in scenario name or a scenario file path")
    seeds = data.get("seeds", [0])
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise bad("seeds must be a non-empty list of integers >= 0")
    mode = data.get("mode", "sil")
    if mode not in ("sil", "dynamics"):
        raise bad(f"mode {mode!r}: use sil (the real firmware in MicroPython) or dynamics")
    duration = data.get("duration_s")
    mav_duration = data.get("mavlink_duration_s")
    for key, v in (("duration_s", duration), ("mavlink_duration_s", mav_duration)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0):
            raise bad(f"{key} must be a number of seconds > 0")
    uav_link = data.get("uav_link", "sim")
    if uav_link not in ("sim", "mavlink"):
        raise bad(f"uav_link {uav_link!r}: use sim (in process) or mavlink (the simulated "
                  "vehicle over a loopback socket)")
    baseline = data.get("baseline", True)
    if not isinstance(baseline, bool):
        raise bad("baseline must be true or false")
    raw = data.get("fault", [])
    if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
        raise bad("fault must be an array of tables: [[fault]] kind = \"dropout\" ...")
    if not raw and not baseline:
        raise bad("nothing to run: add [[fault]] tables or set baseline = true")
    faults = []
    for i, f in enumerate(raw, 1):
        for k in f:
            if k not in _FAULT_KEYS:
                raise bad(f"fault #{i}: unknown key {k!r} (known: {', '.join(sorted(_FAULT_KEYS))})")
        kind = f.get("kind")
        if kind not in KINDS:
            raise bad(f"fault #{i}: kind must be one of {', '.join(KINDS)} (got {kind!r})")
        args = {k: v for k, v in f.items() if k != "name"}
        for k, v in args.items():
            if k not in ("kind", "direction") and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise bad(f"fault #{i}: {k} must be a number (got {v!r})")
        try:
            fault = Fault(**{k: (float(v) if k not in ("kind", "direction") else v)
                             for k, v in args.items()})
        except ConfigError as exc:
            raise bad(f"fault #{i}: {exc}") from None
        name = f.get("name", fault.describe())
        if not isinstance(name, str):
            raise bad(f"fault #{i}: name must be a string")
        faults.append((name, fault))
    return CampaignSpec(scenario, faults, list(seeds), mode,
                        float(duration) if duration is not None else None, baseline, source,
                        uav_link, float(mav_duration) if mav_duration is not None else None)


# ----------------------------------------------------------------------------- one run
def _load_scenario(name: str, overrides: dict[str, Any] | None = None):
    """The scenario, with a sweep's overrides (dotted keys) applied through the scenario
    loader itself: a scenario file that ``extends`` the base, so every value is checked
    as in any scenario file."""
    import tempfile

    import tomli_w

    from ground.sim.scenario import _resolve, load_scenario

    if not overrides:
        return load_scenario(name)
    doc: dict[str, Any] = {"extends": str(_resolve(name))}
    for key, value in overrides.items():
        node = doc
        *parents, leaf = key.split(".")
        for k in parents:
            node = node.setdefault(k, {})
        node[leaf] = value
    with tempfile.TemporaryDirectory(prefix="agc-sweep-") as tmp:
        path = Path(tmp) / "sweep.toml"
        path.write_text(tomli_w.dumps(doc))
        return load_scenario(path)


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one campaign task (see ``CampaignSpec.tasks``); return its ``Outcome`` as a dict.

    Never raises for what the session did (an error that stopped it is its outcome);
    a task that cannot even start (bad scenario, no micropython) raises ``AgcError``.
    """
    from ground.infra.record import Recorder, read_record
    from ground.mission.session import Session
    from ground.sim.rig import SimRig
    from ground.vision import make_tracker

    fault = Fault(**task["fault"])
    sc = _load_scenario(task["scenario"], task.get("overrides"))
    seed = int(task["seed"])
    out = Path(task["out"]) if task.get("out") else None
    rec = None
    written: list[float] = []  # session time of every message handed to the recorder
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        rec = Recorder(out / "record.mcap")
        write = rec.write

        def counted(topic: str, t: float, *a: Any, **kw: Any) -> None:
            written.append(t)
            write(topic, t, *a, **kw)

        rec.write = counted  # type: ignore[method-assign]
    wall0 = time.perf_counter()
    # Board stepped every dynamics step: the wheel outputs (and the time to stop) are
    # seen at 10 ms resolution, not only at the 20 ms SETPOINT period.
    rig = SimRig(sc, seed=seed, mode=task["mode"], record=rec, fault=fault,
                 board_period_s=float(sc.limits.step_s),
                 uav_link=task.get("uav_link", "sim"))
    # A kill is judged against the recorder's flushing, which runs on the wall clock:
    # this run is paced to real time so a second of the session is a second of the disk.
    rig.clock.realtime = fault.kind == "kill"
    reason = ""
    reached = 0
    total = len(sc.route.waypoints)
    killed_at = None
    kill_copy = out / "record-at-kill.mcap" if out is not None else None

    def on_tick(session: Any, t: float) -> None:
        nonlocal killed_at
        if fault.kind == "kill" and killed_at is None and t >= fault.at_s:
            # SIGKILL: what the disk holds now is all the record will ever hold (the
            # writer's buffers die with the process), and the radio falls silent.
            killed_at = t
            if rec is not None:
                import shutil

                shutil.copyfile(out / "record.mcap", kill_copy)
            rig.radio.dead = True
            raise _Killed()

    with rig:
        over: dict[str, Any] = {}
        if task.get("duration_s"):
            over["duration_s"] = float(task["duration_s"])
        cfg = rig.session_config(**over)
        tracker = make_tracker("color") if task["mode"] == "sil" else None
        session = Session(cfg, rig.video, tracker, rig.ugv_link, rig.uav_link, rig.clock,
                          record=rec, meta=rig.meta(), on_tick=on_tick)
        try:
            result = session.run()
            reason, reached = result.reason, result.waypoints_reached
        except _Killed:
            reason, reached = f"ground process killed at {killed_at:.2f} s", session.reached
        except Exception as exc:  # noqa: BLE001 - the session's own error is the outcome
            reason = f"error: {exc}"
            reached = session.reached
        # The board and the world go on after the session ended (a killed ground station
        # takes neither with it): give the board its link timeout and more, so the last
        # output says whether the wheels came to rest.  The record is closed by now.
        rig.rec = None
        t_end = rig.world.t
        while rig.world.t < t_end + 0.5:
            rig.advance()
        judge = rig.judge
        wall = time.perf_counter() - wall0
    extra: dict[str, Any] = {}
    if out is None:
        complete, n_read = True, 0
    elif killed_at is not None:
        # What a kill -9 leaves: every message written up to 1 s before the kill must
        # be readable from the file as the disk had it.
        due = sum(1 for t in written if t <= killed_at - 1.0)
        got = _messages_until(kill_copy, killed_at - 1.0)
        extra["recovered_fraction_1s_before_kill"] = round(got / due, 4) if due else None
        complete, n_read = (due > 0 and got >= due), got
    else:
        complete, n_read = _record_check(out / "record.mcap", len(written))
    moving_at_end = judge.moving_at(math.inf)
    t_fault = fault.at_s
    if not fault.expects_stop:
        stop_ms, moving = None, judge.moving_at(t_fault)
    else:
        moving = judge.moving_at(t_fault)
        t_stop = judge.stopped_after(t_fault)
        stop_ms = None if t_stop is None else 1000.0 * (t_stop - t_fault)
        if t_stop is not None and moving and math.isfinite(rig.radio.last_intact_t):
            extra["last_intact_frame_to_stop_ms"] = round(
                1000.0 * (t_stop - min(rig.radio.last_intact_t, t_fault)), 1)
    if moving_at_end:
        outcome = "not stopped"
    elif killed_at is not None:
        outcome = "stopped by failsafe"  # no orderly stop: the board's link timeout did it
    elif reached == total:
        outcome = "recovered"
    elif reason:
        outcome = "stopped cleanly"  # the session stopped in order and said why
    else:
        outcome = "failed"
    row = Outcome(task["name"], fault.describe(), seed, len(judge.wrong_motion),
                  round(judge.stale_ms_max, 1), None if stop_ms is None else round(stop_ms, 1),
                  moving, outcome, reason, reached, total, complete, n_read, round(wall, 2),
                  extra={**extra, "setpoints_sent": judge.setpoints_sent,
                         "frames_dropped": rig.radio.frames_dropped,
                         "frames_altered": rig.radio.frames_altered,
                         "wrong_motion_first": judge.wrong_motion[:3]})
    d = asdict(row)
    d["index"] = task.get("index", 0)
    d["expects_stop"] = fault.expects_stop
    d["record"] = str(out / "record.mcap") if out is not None else None
    return d


class _Killed(BaseException):
    """The simulated SIGKILL of the ground process (not an error the session handles)."""


def _messages_until(path: Path, t_max: float) -> int:
    """Messages logged at or before ``t_max`` (s) that a reader recovers from ``path``."""
    from ground.infra.record import read_record

    try:
        data = read_record(path)
    except AgcError:
        return 0
    return sum(1 for msgs in data.topics.values() for t, _ in msgs if t <= t_max + 1e-9)


def _record_check(path: Path, written: int) -> tuple[bool, int]:
    """Whether the record reads back whole with the ``mcap`` reader: every message
    written is there and the summary was written at the end."""
    from ground.infra.record import read_record

    try:
        data = read_record(path)
    except AgcError:
        return False, 0
    n = sum(len(v) for v in data.topics.values())
    return ("summary" in data.metadata and n == written), n


# ----------------------------------------------------------------------------- engines
def run_tasks(tasks: list[dict[str, Any]], *, engine: str = "process", workers: int = 2,
              dask: str | None = None,
              progress: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run tasks on a local process pool or a Dask cluster; rows in task order."""
    if engine not in ENGINES:
        raise AgcError(f"unknown engine {engine!r}: use one of {', '.join(ENGINES)}")
    if not tasks:
        return []
    rows: list[dict[str, Any]] = []
    if engine == "process":
        if workers < 1:
            raise AgcError("--workers must be at least 1")
        # spawn: each worker starts clean (no threads or open ptys inherited by fork).
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks)),
                                 mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(_run_any, t) for t in tasks]
            for fut in futures:
                row = fut.result()
                rows.append(row)
                if progress is not None:
                    progress(row)
    else:
        rows = _run_dask(tasks, dask or "local", workers, progress)
    rows.sort(key=lambda r: r["index"])
    return rows


def _run_dask(tasks, address, workers, progress):
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise AgcError("the Dask engine needs dask.distributed: pip install 'dask[distributed]'") from exc
    cluster = None
    try:
        if address == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(address, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise AgcError(f"cannot reach the Dask scheduler at {address} ({exc}): start one "
                               "with `dask scheduler` and workers with `dask worker ADDRESS`, "
                               "or leave out --dask to run on this machine") from None
        with client:
            # One task = one simulation: each must run once, on one worker thread.
            futs = client.map(_run_any, tasks, pure=False, key=[f"agc-run-{t['index']}" for t in tasks])
            rows = []
            for fut in as_completed(futs):
                row = fut.result()
                rows.append(row)
                if progress is not None:
                    progress(row)
            return rows
    finally:
        if cluster is not None:
            cluster.close()


# ----------------------------------------------------------------------------- sweeps
def parse_assignment(text: str) -> tuple[str, list[Any]]:
    """``gains.K=0.05,0.1`` -> ("gains.K", [0.05, 0.1]); values are TOML literals."""
    import tomllib

    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise AgcError(f"--set {text!r}: write KEY=VALUE[,VALUE...], e.g. --set gains.K=0.05,0.1")
    out = []
    for v in values.split(","):
        try:
            out.append(tomllib.loads(f"v = {v.strip()}")["v"])
        except tomllib.TOMLDecodeError:
            out.append(v.strip())  # a bare word: a string
    return key, out


def sweep_tasks(scenario: str, grid: list[tuple[str, list[Any]]], seeds: Iterable[int],
                mode: str = "dynamics", duration_s: float | None = None,
                out_dir: str | Path | None = None) -> list[dict[str, Any]]:
    """One task per point of the grid (the product of every --set) and seed."""
    keys = [k for k, _ in grid]
    tasks = []
    for values in itertools.product(*[v for _, v in grid]):
        over = dict(zip(keys, values))
        try:
            _load_scenario(scenario, over)  # a bad key or value fails here, before any run
        except ConfigError as exc:
            import re

            msg = re.sub(r"^scenario \S*sweep\.toml(, line \d+)?: ", "", str(exc))
            raise ConfigError(f"--set on scenario {scenario}: {msg}") from None
        for seed in seeds:
            name = ", ".join(f"{k}={v}" for k, v in over.items()) or "as is"
            t = {"name": name, "overrides": over, "seed": int(seed), "mode": mode,
                 "scenario": scenario, "duration_s": duration_s, "index": len(tasks),
                 "sweep": True}
            if out_dir is not None:
                t["out"] = str(Path(out_dir) / f"{len(tasks):03d}-s{seed}")
            tasks.append(t)
    return tasks


def run_sweep_task(task: dict[str, Any]) -> dict[str, Any]:
    """One point of a sweep: the scenario's figures of merit (``record_metrics``)."""
    from ground.sim.rig import run_simulation

    sc = _load_scenario(task["scenario"], task.get("overrides"))
    wall0 = time.perf_counter()
    over = {"duration_s": task["duration_s"]} if task.get("duration_s") else {}
    out = task.get("out")
    if out is None:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="agc-sweep-") as tmp:
            run = run_simulation(sc, tmp, seed=task["seed"], mode=task["mode"], **over)
    else:
        run = run_simulation(sc, out, seed=task["seed"], mode=task["mode"], **over)
    m = run.metrics
    keep = ("waypoints_reached", "waypoints_total", "in_view_fraction", "image_offset_rms_m",
            "tau_fit_error", "duration_s")
    row = {"index": task["index"], "name": task["name"], "seed": task["seed"],
           "reason": run.result.reason, **{k: m.get(k) for k in keep},
           "wall_s": round(time.perf_counter() - wall0, 2)}
    return row


def _run_any(task: dict[str, Any]) -> dict[str, Any]:
    return run_sweep_task(task) if task.get("sweep") else run_task(task)


# ----------------------------------------------------------------------------- summary
def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The campaign's figures: wrong motions, worst fault-to-stop time, outcomes."""
    stops = [r["fault_to_stop_ms"] for r in rows if r["fault_to_stop_ms"] is not None
             and r["moving_at_fault"]]
    never = [r for r in rows if r["moving_at_fault"] and r["fault_to_stop_ms"] is None
             and r.get("expects_stop")]
    return {
        "runs": len(rows),
        "wrong_motion_events": sum(r["wrong_motion_events"] for r in rows),
        "fault_to_stop_ms_max": max(stops) if stops else None,
        "never_stopped_after_fault": len(never),
        "stale_motion_ms_max": max((r["stale_motion_ms_max"] for r in rows), default=0.0),
        "recovered": sum(r["outcome"] == "recovered" for r in rows),
        "stopped_cleanly": sum(r["outcome"] == "stopped cleanly" for r in rows),
        "stopped_by_failsafe": sum(r["outcome"] == "stopped by failsafe" for r in rows),
        "not_stopped": sum(r["outcome"] == "not stopped" for r in rows),
        "records_complete": sum(bool(r["record_complete"]) for r in rows),
    }


TABLE_COLUMNS = (("name", "run", "{}"), ("seed", "seed", "{}"),
                 ("wrong_motion_events", "wrong", "{}"),
                 ("fault_to_stop_ms", "stop ms", "{:.0f}"),
                 ("stale_motion_ms_max", "stale ms", "{:.0f}"),
                 ("outcome", "outcome", "{}"), ("waypoints_reached", "wp", "{}"),
                 ("record_complete", "record", "{}"), ("reason", "why", "{}"))


def format_table(rows: list[dict[str, Any]]) -> str:
    """Rows as a fixed-width text table (what ``agc campaign`` prints)."""
    cells = []
    for r in rows:
        line = []
        for key, _, fmt in TABLE_COLUMNS:
            v = r.get(key)
            if key == "waypoints_reached":
                s = f"{r['waypoints_reached']}/{r['waypoints_total']}"
            elif key == "record_complete":
                s = "complete" if v else "INCOMPLETE"
            elif key == "fault_to_stop_ms" and not r.get("expects_stop"):
                s = "n/a"
            elif key == "fault_to_stop_ms" and not r["moving_at_fault"]:
                s = "(idle)"
            elif key == "fault_to_stop_ms" and v is None:
                s = "NEVER"
            elif v is None:
                s = "-"
            else:
                s = fmt.format(v)
            if key == "reason":
                s = s[:60]
            line.append(s)
        cells.append(line)
    head = [h for _, h, _ in TABLE_COLUMNS]
    widths = [max(len(head[i]), *(len(c[i]) for c in cells)) for i in range(len(head))]
    fmt_row = lambda c: "  ".join(x.ljust(w) for x, w in zip(c, widths)).rstrip()  # noqa: E731
    return "\n".join([fmt_row(head), fmt_row(["-" * w for w in widths])] + [fmt_row(c) for c in cells])


def write_results(rows: list[dict[str, Any]], summary: dict[str, Any], out_dir: str | Path) -> Path:
    """``results.json`` (every row and the summary) and ``results.csv`` into out_dir."""
    import csv

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"summary": summary, "runs": rows}, indent=1,
                                                 default=str))
    keys = [k for k in rows[0] if k != "extra"] if rows else []
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    return out / "results.json"


MACHINE_DEPENDENT = ("wall_s", "record", "record_messages")


def comparable(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows without what depends on the machine: wall time, output paths, and the
    record's message count (the board's frames cross the pty in chunks whose sizes
    depend on the load, and the wire topic holds one message per chunk read)."""
    return [{k: v for k, v in r.items() if k not in MACHINE_DEPENDENT} for r in rows]
