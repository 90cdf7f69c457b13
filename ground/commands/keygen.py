"""``agc keygen FILE``: a new link key for signed UGV frames (install it with ``agc flash --key``)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("keygen")
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--force", is_flag=True, help="Replace an existing key file (the robot holding "
              "the old key then obeys only the old one until flashed again).")
def keygen(path: Path, force: bool) -> None:
    """Write a new random 32-byte link key to PATH (64 hex digits, mode 0600).

    Install it on the board with `agc flash --key PATH` and give the same file to the
    ground station (`agc sim --key PATH`): the board then obeys motion only from frames
    signed with it (protocol/SPEC.md section 7).
    """
    from ground.infra.keys import key_id, write_key

    key = write_key(path, force)
    click.echo(f"wrote link key {key_id(key)} to {path} (keep it secret: it drives the robot)")
