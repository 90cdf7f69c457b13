"""The root CLI: --help and --version work and stay free of heavy imports."""

import subprocess
import sys

from click.testing import CliRunner

from ground.cli import cli


def test_version_and_help():
    runner = CliRunner()
    res = runner.invoke(cli, ["--version"])
    assert res.exit_code == 0 and "agc" in res.output
    res = runner.invoke(cli, ["--help"])
    assert res.exit_code == 0 and "Commands" in res.output


def test_help_does_not_import_opencv_or_pymavlink():
    code = (
        "import sys\n"
        "from ground.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "bad = [m for m in ('cv2', 'pymavlink', 'matplotlib') if m in sys.modules]\n"
        "print('IMPORTED', bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "IMPORTED []" in out
