"""The README's command table says what ``--help`` says.

Each row's code spans (``agc CMD ...``) are read as a usage line: every option named
must exist on that command (or subcommand); an option in [brackets] must be optional,
one outside them required (by click, or by its help text saying so); a choice written
``a|b`` must list exactly the choices; every command has a row, a plain command's row
names all its options, and a group's rows name all its subcommands.
"""

from __future__ import annotations

import re
from pathlib import Path

import click
import pytest

from ground.cli import cli

README = Path(__file__).resolve().parents[1] / "README.md"


def _rows() -> list[list[str]]:
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Commands", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        if line.startswith("| `agc"):
            first = re.split(r"(?<!\\)\|", line)[1]
            rows.append([s.replace("\\|", "|") for s in re.findall(r"`([^`]*)`", first)])
    return rows


def _opt(cmd: click.Command, token: str) -> click.Option | None:
    for p in cmd.params:
        if isinstance(p, click.Option) and (token in p.opts or token in p.secondary_opts):
            return p
    return None


def _check_span(span: str, cmd: click.Command, ctx: click.Context, tokens: list[str],
                depth: list[int], used: dict) -> None:
    """Walk ``tokens`` (after the command path) against ``cmd``'s options."""
    i = 0
    while i < len(tokens):
        tok = tokens[i]
        if tok == "[":
            depth[0] += 1
        elif tok == "]":
            depth[0] -= 1
        elif tok.startswith("-") and tok != "-":
            opt = _opt(cmd, tok)
            assert opt is not None, f"README `{span}`: {ctx.command_path} has no option {tok}"
            used.setdefault(ctx.command_path, set()).add(opt.name)
            required = opt.required or "required" in (opt.help or "").lower()
            if depth[0] == 0:
                assert required, f"README `{span}`: {tok} is optional, write it in [brackets]"
            else:
                assert not opt.required, f"README `{span}`: {tok} is required, drop its brackets"
            nxt = tokens[i + 1] if i + 1 < len(tokens) else ""
            if not opt.is_flag and nxt not in ("", "[", "]") and not nxt.startswith("-"):
                if isinstance(opt.type, click.Choice) and "|" in nxt:
                    assert set(nxt.split("|")) == set(opt.type.choices), (
                        f"README `{span}`: {tok} {nxt} but the choices are {list(opt.type.choices)}")
                i += 1
        i += 1


def _walk(span: str, cmd: click.Command, ctx: click.Context, tokens: list[str], used: dict,
          mentioned: dict) -> None:
    if isinstance(cmd, click.Group) and tokens and tokens[0] not in "[]" and not tokens[0].startswith("-"):
        names = tokens[0].split("|")
        subs = [cmd.get_command(ctx, n) for n in names]
        if all(s is not None for s in subs):
            if len(names) > 1:
                assert set(names) == set(cmd.list_commands(ctx)), (
                    f"README `{span}`: {' | '.join(names)} but {ctx.command_path} has "
                    f"{cmd.list_commands(ctx)}")
            mentioned.setdefault(ctx.command_path, set()).update(names)
            for n, s in zip(names, subs):
                _walk(span, s, click.Context(s, info_name=n, parent=ctx), tokens[1:], used, mentioned)
            return
    _check_span(span, cmd, ctx, tokens, [0], used)


def test_readme_command_table_matches_help():
    root = click.Context(cli, info_name="agc")
    used: dict[str, set] = {}
    mentioned: dict[str, set] = {}
    rows = _rows()
    assert rows, "README has no command table"
    for spans in rows:
        for span in spans:
            tokens = re.findall(r"\[|\]|[^\s\[\]]+", span)
            assert tokens[0] == "agc", span
            _walk(span, cli, root, tokens[1:], used, mentioned)
    commands = cli.list_commands(root)
    missing = set(commands) - mentioned.get("agc", set())
    assert not missing, f"README's command table has no row for: {sorted(missing)}"
    for name in commands:
        cmd = cli.get_command(root, name)
        ctx = click.Context(cmd, info_name=name, parent=root)
        if isinstance(cmd, click.Group):
            subs = set(cmd.list_commands(ctx)) - mentioned.get(ctx.command_path, set())
            assert not subs, f"README names no `{ctx.command_path} {sorted(subs)[0]}` (of {sorted(subs)})"
        else:
            opts = {p.name for p in cmd.params if isinstance(p, click.Option) and p.name != "help"}
            left = opts - used.get(ctx.command_path, set())
            assert not left, (f"README's row for `agc {name}` lacks "
                              f"{sorted('--' + o.replace('_', '-') for o in left)}")


@pytest.mark.parametrize("row,match", [
    ("| `agc plot RECORD --out DIR` | x |", "--out is optional"),
    ("| `agc flash --port PORT [--board pico\\|esp32]` | x |", "choices are"),
    ("| `agc sim [--no-such]` | x |", "has no option --no-such"),
])
def test_the_check_catches_drift(tmp_path, monkeypatch, row, match):
    """The drifts a new user met: plot's optional --out shown as required, flash's boards
    missing unix, an option that does not exist."""
    fake = tmp_path / "README.md"
    fake.write_text(README.read_text(encoding="utf-8").replace(
        "| command | what it does |\n| --- | --- |\n", "| command | what it does |\n| --- | --- |\n" + row + "\n", 1))
    monkeypatch.setattr(f"{__name__}.README", fake)
    with pytest.raises(AssertionError, match=match):
        test_readme_command_table_matches_help()
