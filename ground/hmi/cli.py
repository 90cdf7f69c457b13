"""The ``--hmi [HOST:]PORT`` option shared by the commands that serve the web HMI.

``hmi_option`` adds the option (``--hmi`` alone = 127.0.0.1:8080); ``start_hmi``
binds the server and prints its URL (with the access token on a non-loopback
address) so the operator can open it.
"""

from __future__ import annotations

import click

DEFAULT_HMI = "127.0.0.1:8080"


class HostPortType(click.ParamType):
    """``PORT``, ``HOST:PORT`` or ``[IPV6]:PORT`` -> (host, port); host defaults to 127.0.0.1."""

    name = "[HOST:]PORT"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        text = str(value).strip()
        host = "127.0.0.1"
        port_text = text
        if text.startswith("["):
            end = text.find("]")
            if end < 0 or text[end + 1:end + 2] != ":":
                self.fail(f"{value!r}: write an IPv6 address as [ADDR]:PORT, e.g. [::1]:8080",
                          param, ctx)
            host, port_text = text[1:end], text[end + 2:]
        elif ":" in text:
            host, port_text = text.rsplit(":", 1)
            if not host:
                self.fail(f"{value!r}: the host before ':' is empty (e.g. 127.0.0.1:8080)",
                          param, ctx)
        if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
            self.fail(f"{value!r}: the port must be a number 0..65535 (0 = any free port), "
                      "e.g. --hmi 8080 or --hmi 127.0.0.1:8080", param, ctx)
        return host, int(port_text)


def hmi_option(f):
    """``--hmi [HOST:]PORT`` (flag value 127.0.0.1:8080)."""
    return click.option(
        "--hmi", "hmi", type=HostPortType(), is_flag=False, flag_value=DEFAULT_HMI, default=None,
        help="Serve the operator's web HMI on [HOST:]PORT (--hmi alone: 127.0.0.1:8080; "
             "port 0 = any free port). On an address other than 127.0.0.1 an access token, "
             "printed with the URL, is needed to control.")(f)


def start_hmi(addr: tuple[str, int], server=None):
    """Start an ``HmiServer`` on ``addr`` (or the one given) and print its URL; return it."""
    from ground.hmi.server import HmiServer

    if server is None:
        server = HmiServer(*addr)
    url = server.start()
    click.echo(f"HMI: {url}")
    if server.token:
        click.echo("HMI: not on 127.0.0.1: control needs the access token in this URL; "
                   "viewers without it can only watch")
    click.echo(f"HMI: MJPEG video at {url.split('?', 1)[0]}video.mjpg "
               "(for an <img>, VLC or ffplay)")
    return server
