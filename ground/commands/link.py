"""``agc link``: tools for the UGV radio link (pyserial URLs everywhere).

``agc link ping PORT`` -- HELLO round trips to the board, with latency statistics.
``agc link monitor PORT`` -- decodes the link live, both directions: frames and rates
per message, rejected frames by reason, the last TELEMETRY (``ground.links.monitor``).
"""

from __future__ import annotations

import statistics
import time

import click


@click.group()
def link() -> None:
    """Debug the UGV radio link: ping the board, watch the traffic."""


@link.command()
@click.argument("port")
@click.option("--count", "-c", type=click.IntRange(min=1), default=10, show_default=True,
              help="How many HELLO round trips.")
@click.option("--interval", type=click.FloatRange(min=0.0), default=0.2, show_default=True,
              help="Seconds between HELLOs.")
@click.option("--timeout", "timeout_s", type=click.FloatRange(min=0.001), default=1.0,
              show_default=True, help="Seconds to wait for each answer.")
@click.option("--baud", type=click.IntRange(min=50), default=9600, show_default=True,
              help="The radio's UART rate.")
def ping(port: str, count: int, interval: float, timeout_s: float, baud: int) -> None:
    """Send HELLO to the board on PORT COUNT times; print each round trip and the statistics.

    Exits 1 when no HELLO was answered."""
    from ground.links.monitor import ping as do_ping
    from ground.links.ugv import open_ugv_link

    with open_ugv_link(port, baud) as ugv:
        rtts = []
        for i in range(count):
            (rtt,) = do_ping(ugv, 1, 0.0, timeout_s)
            rtts.append(rtt)
            if rtt is None:
                click.echo(f"HELLO {i + 1}: no answer within {timeout_s:g} s")
            else:
                p = ugv.peer
                click.echo(f"HELLO {i + 1}: {rtt * 1e3:.2f} ms (board {p.role_name}, protocol "
                           f"{p.major}.{p.minor}, firmware {'.'.join(map(str, p.software))})")
            if i + 1 < count:
                time.sleep(interval)
    got = sorted(r * 1e3 for r in rtts if r is not None)
    lost = count - len(got)
    line = f"{count} sent, {len(got)} answered, {100 * lost / count:.0f} % lost"
    if got:
        p99 = got[min(len(got) - 1, int(round(0.99 * (len(got) - 1))))]
        line += (f"; round trip min {got[0]:.2f} / median {statistics.median(got):.2f} / "
                 f"mean {statistics.fmean(got):.2f} / p99 {p99:.2f} / max {got[-1]:.2f} ms")
    click.echo(line)
    if not got:
        raise SystemExit(1)


@link.command()
@click.argument("port")
@click.option("--relay", default=None, metavar="URL|pty",
              help="Sit in the middle: forward every byte between PORT (the radio) and URL (the "
                   "ground station's side; `pty` makes a pseudo-terminal and prints its path) and "
                   "decode each direction.  Without it, only listen on PORT (e.g. a third radio "
                   "on the link's channel, which hears both sides).")
@click.option("--interval", type=click.FloatRange(min=0.05), default=1.0, show_default=True,
              help="Seconds between status reports.")
@click.option("--duration", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Stop after this many seconds (default: until Ctrl-C).")
@click.option("--baud", type=click.IntRange(min=50), default=9600, show_default=True,
              help="The radio's UART rate.")
def monitor(port: str, relay: str | None, interval: float, duration: float | None, baud: int) -> None:
    """Decode the UGV radio on PORT live: rates, rejected frames by reason, last TELEMETRY."""
    from ground.links.monitor import Monitor

    with Monitor(port, relay, baud) as mon:
        if mon.relay_port is not None:
            click.echo(f"relaying {port} <-> {mon.relay_port}: point the ground station at "
                       f"{mon.relay_port}")
        else:
            click.echo(f"listening on {port}")
        t_end = None if duration is None else time.monotonic() + duration
        t_next = time.monotonic() + interval
        try:
            while t_end is None or time.monotonic() < t_end:
                if mon.step() == 0:
                    time.sleep(0.001)
                if time.monotonic() >= t_next:
                    t_next += interval
                    for line in mon.report():
                        click.echo(line)
        except KeyboardInterrupt:
            pass
        click.echo("total")
        for line in mon.report():
            click.echo(line)
