"""``agc plot``: redraw a session's figures from its record alone."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.argument("record", type=click.Path(dir_okay=True, path_type=Path))
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder for the PNG figures (default: the record's folder).")
def plot(record: Path, out: Path | None) -> None:
    """Draw the figures of RECORD (a record.mcap, or the folder holding it) as PNG files."""
    from ground.commands.sim import print_summary
    from ground.mission.plots import make_figures
    from ground.infra.record import read_record, record_metrics

    if record.is_dir():
        record = record / "record.mcap"
    data = read_record(record)
    if data.truncated:
        click.echo(f"agc: warning: {record} is TRUNCATED (the run did not close it): "
                   f"recovered {data.recovered()}; the figures say so", err=True)
    out_dir = out if out is not None else record.parent
    metrics = dict(record_metrics(data), K=data.meta.get("K"))
    figures = make_figures(data, out_dir)
    print_summary(metrics, None, figures, record)
