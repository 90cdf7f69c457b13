"""``agc waypoints FILE``: show the route a waypoint file gives the UGV, and convert it.

Reads a CSV in metres, a QGC WPL 110 mission (QGroundControl, Mission Planner) or a
QGroundControl .plan (``ground.mission.waypoints``), prints every waypoint in metres
east/north of the origin with leg and cumulative distances and each skipped item,
and with ``--to`` writes the route in another format.
"""

from __future__ import annotations

from pathlib import Path

import click

from ground.mission.waypoints import DEFAULT_MAX_RADIUS_M, FORMATS


class HomeType(click.ParamType):
    """``LAT,LON[,ALT]`` in degrees and metres (AMSL)."""

    name = "LAT,LON,ALT"

    def convert(self, value, param, ctx):
        from ground.errors import WaypointFileError
        from ground.mission.waypoints import Geodetic, parse_home
        if isinstance(value, Geodetic):
            return value
        try:
            return parse_home(value)
        except WaypointFileError as exc:
            self.fail(str(exc), param, ctx)


def _m(v: float, width: int) -> str:
    """Metres with cm resolution, without a "-0.00" for a point on an axis."""
    text = f"{v:.2f}"
    return f"{'0.00' if text == '-0.00' else text:>{width}}"


_FMT_NAMES = {"csv": "CSV, metres", "wpl": "QGC WPL 110", "plan": "QGroundControl plan"}


def print_route(route) -> None:
    """The route as a table (stdout), then its warnings (stderr)."""
    if route.home is not None:
        click.echo(f"{route.path}: {_FMT_NAMES[route.fmt]}, {len(route.points)} waypoints, "
                   f"home {route.home}")
        click.echo("metres east/north of home on its local tangent plane (WGS-84); "
                   "the UGV starts at home")
    else:
        click.echo(f"{route.path}: {_FMT_NAMES[route.fmt]}, {len(route.points)} waypoints")
        click.echo("metres east/north of the UGV's start position (the session's ground frame)")
    click.echo(f"{'#':>3}  {'east m':>9}  {'north m':>9}  {'leg m':>8}  {'total m':>8}  from")
    total = 0.0
    for i, (w, leg) in enumerate(zip(route.waypoints, route.legs()), 1):
        total += leg
        line = w.where.rsplit(":", 1)[-1].strip() if w.where.count(":") else w.where
        src = f"line {line}" if line.isdigit() else w.where.split(": ", 1)[-1]
        click.echo(f"{i:>3}  {_m(w.east, 9)}  {_m(w.north, 9)}  {_m(leg, 8)}  {_m(total, 8)}  {src}")
    click.echo(f"route length {total:.2f} m")
    for warning in route.warnings:
        click.echo(f"warning: {warning}", err=True)


@click.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--to", "to", type=click.Choice(FORMATS), default=None,
              help="Convert the route to this format (csv: metres; wpl: QGC WPL 110; plan: "
                   "QGroundControl .plan).")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the converted route to this file (default: print it on stdout).")
@click.option("--force", is_flag=True, help="Overwrite --out if it exists.")
@click.option("--max-radius", "max_radius", type=click.FloatRange(min=0.0, min_open=True),
              default=DEFAULT_MAX_RADIUS_M, show_default=True,
              help="Refuse a route with a waypoint farther than this (m) from its origin.")
@click.option("--home", "home", type=HomeType(), default=None,
              help="Geodetic position of the UGV's start, LAT,LON,ALT (degrees, m AMSL): needed "
                   "to write a CSV route as wpl/plan; for a mission file it replaces the file's home.")
def waypoints(file: Path, to: str | None, out: Path | None, force: bool, max_radius: float,
              home) -> None:
    """Print the route in FILE (CSV in metres, QGC WPL 110 or QGroundControl .plan).

    Shows each waypoint in metres with leg and total distances, and warns about each
    mission item that is not a waypoint (take-off, loiter, speed change, ...).  With
    --to, converts the route (add --out to write a file).
    """
    from ground.errors import WaypointFileError
    from ground.mission.waypoints import load_route, route_to_text

    if out is not None and to is None:
        raise click.UsageError("--out needs --to csv|wpl|plan (the format to write)")
    route = load_route(file, max_radius_m=max_radius, home=home)
    if to is None:
        print_route(route)
        return
    text = route_to_text(route, to, home)
    for warning in route.warnings:
        click.echo(f"warning: {warning}", err=True)
    if out is None:
        click.echo(text, nl=False)
        return
    if out.exists() and not force:
        raise WaypointFileError(f"{out} exists; give another --out or add --force to overwrite it")
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise WaypointFileError(f"cannot write {out}: {exc.strerror}; check the folder exists "
                                "and is writable") from None
    click.echo(f"wrote {len(route.points)} waypoints to {out} ({_FMT_NAMES[to]})")
