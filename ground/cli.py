"""The ``agc`` command line: a click root group with lazily imported subcommands.

Each subcommand lives in its own module and is imported only when it is invoked (or
when its own ``--help`` is asked for), so ``agc --help`` and ``agc --version`` never
import OpenCV or pymavlink.  Commands are thin: they parse options and call library
code; user errors (``AgcError``) become one line on stderr and exit status 2.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

import click

from ground import __version__
from ground.errors import AgcError

# name -> "module:attribute"; the attribute is a click command or group.
LAZY_COMMANDS: dict[str, str] = {
    "sim": "ground.commands.sim:sim",
    "run": "ground.commands.run:run",
    "link": "ground.commands.link:link",
    "plot": "ground.commands.plot:plot",
    "replay": "ground.commands.replay:replay",
    "track": "ground.commands.track:track",
    "calibrate": "ground.commands.calibrate:calibrate",
    "colors": "ground.commands.colors:colors",
    "proto": "ground.commands.proto:proto",
    "flash": "ground.commands.flash:flash",
    "keygen": "ground.commands.keygen:keygen",
    "bench": "ground.bench.cli:bench",
    "campaign": "ground.commands.campaign:campaign",
    "sweep": "ground.commands.campaign:sweep",
    "waypoints": "ground.commands.waypoints:waypoints",
    "uav": "ground.commands.uav:uav",
    "fake-vehicle": "ground.commands.fake_vehicle:fake_vehicle",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args, lazy: dict[str, str] | None = None,
                 summaries: dict[str, str] | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy = dict(lazy or {})
        self.summaries = dict(summaries or {})

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | self._available())

    def _available(self) -> set[str]:
        out = set()
        for name, target in self.lazy.items():
            module = target.split(":", 1)[0]
            if importlib.util.find_spec(module) is not None:
                out.add(name)
        return out

    def get_command(self, ctx, cmd_name):
        cmd = super().get_command(ctx, cmd_name)
        if cmd is not None or cmd_name not in self.lazy:
            return cmd
        module_name, attr = self.lazy[cmd_name].split(":", 1)
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                return None
            raise
        return getattr(module, attr)

    def format_commands(self, ctx, formatter):
        # Listing short help would import every command module; keep --help instant
        # by showing the one-line summaries registered here instead.
        rows = [(name, self.summaries.get(name, "")) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


COMMAND_SUMMARIES = {
    "sim": "Run a simulated mission end to end (the default: the paper's scenario).",
    "run": "Run a real session: video, the UGV's radio and a UAV (or none), after a pre-flight check.",
    "link": "Debug the UGV radio: HELLO round trips (ping), live decoding of both directions (monitor).",
    "plot": "Redraw a session's figures from its record.",
    "replay": "Play a session record back (real time or faster); render its video.",
    "track": "Track the UGV's markers in a video and write poses to CSV.",
    "calibrate": "Calibrate the UAV camera from chessboard images or a video.",
    "colors": "Propose HSV ranges for a marker from a picture.",
    "proto": "Encode and decode frames of the agc radio protocol.",
    "flash": "Copy the UGV firmware to a MicroPython board over mpremote.",
    "keygen": "Make a link key for signed UGV frames (install it with flash --key).",
    "bench": "Benchmarks that print figures (and a JSON line).",
    "campaign": "Inject faults into many simulated sessions; print the table of outcomes.",
    "sweep": "Run a scenario over a grid of settings and seeds.",
    "waypoints": "Show a waypoint file's route in metres and convert between CSV, QGC WPL and .plan.",
    "uav": "Look at a MAVLink vehicle: status, live monitor.",
    "fake-vehicle": "A simulated ArduCopter/PX4 on a MAVLink endpoint, in real time.",
}


class Context:
    """The object every command receives (``@click.pass_obj``): global settings."""

    def __init__(self, verbose: int = 0):
        self.verbose = verbose


@click.group(cls=LazyGroup, lazy=LAZY_COMMANDS, summaries=COMMAND_SUMMARIES, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="agc")
@click.option("-v", "--verbose", count=True, help="More diagnostics on stderr (repeat for more).")
@click.pass_context
def cli(ctx: click.Context, verbose: int) -> None:
    """agc: a drone and a ground robot inspecting a site together, a person in the loop.

    Run `agc sim` to fly the paper's mission in the simulated world (no hardware).
    """
    ctx.obj = Context(verbose=verbose)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: user errors become one line and exit status 2."""
    try:
        cli.main(args=argv, prog_name="agc", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except AgcError as exc:
        click.echo(f"agc: error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
