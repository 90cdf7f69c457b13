"""``agc keygen``: a fresh secret key file, never silently overwritten."""

import os
import stat

from click.testing import CliRunner

from ground.cli import cli
from ground.errors import ConfigError
from ground.infra.keys import read_key


def test_keygen_writes_a_private_random_key(tmp_path):
    a, b = tmp_path / "a.key", tmp_path / "b.key"
    for p in (a, b):
        r = CliRunner().invoke(cli, ["keygen", str(p)])
        assert r.exit_code == 0, r.output
    ka, kb = read_key(a), read_key(b)
    assert len(ka) == 32 and ka != kb
    assert stat.S_IMODE(os.stat(a).st_mode) == 0o600
    assert ka.hex() not in r.output


def test_keygen_keeps_an_existing_key_unless_forced(tmp_path):
    p = tmp_path / "robot.key"
    CliRunner().invoke(cli, ["keygen", str(p)])
    old = p.read_text()
    r = CliRunner().invoke(cli, ["keygen", str(p)])
    assert isinstance(r.exception, ConfigError)
    assert "exists" in str(r.exception) and "--force" in str(r.exception)
    assert p.read_text() == old
    assert CliRunner().invoke(cli, ["keygen", "--force", str(p)]).exit_code == 0
    assert p.read_text() != old
