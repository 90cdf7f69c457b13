"""tests/mpy/spec_vectors.py, the spec's vectors as a module for devices, is in step with SPEC.md."""

import subprocess
import sys

from protocol import vectors


def test_the_vectors_module_is_generated_from_the_current_spec():
    assert vectors.SPEC_MODULE.read_text() == vectors.spec_module(vectors.SPEC.read_text()), \
        "run: python3 -m protocol.vectors --write"


def test_the_module_holds_every_vector_row_of_the_spec():
    text = vectors.SPEC.read_text()
    ns: dict = {}
    exec(vectors.spec_module(text), ns)
    frames = [r for r in vectors.spec_rows(text, "vectors") if len(r) == 5 and r[0] != "message"]
    assert len(ns["FRAMES"]) == len(frames) == len(vectors.VECTORS)
    assert len(ns["REJECTS"]) == len(vectors.reject_vectors())
    assert len(ns["SIGNED"]) == len(vectors.signed_vectors())
    assert ns["SIGN_KEY"] == vectors.TEST_KEY
    assert [f[4] for f in ns["FRAMES"]] == [vectors.frame(n, s, v) for n, s, v in vectors.VECTORS]


def test_check_names_the_stale_module_and_fails(tmp_path, monkeypatch):
    stale = tmp_path / "spec_vectors.py"
    stale.write_text("FRAMES = []\n")
    monkeypatch.setattr(vectors, "SPEC_MODULE", stale)
    assert vectors.main(["--check"]) == 1
    assert vectors.main(["--write"]) == 0
    assert vectors.main(["--check"]) == 0
    assert stale.read_text() == vectors.spec_module(vectors.SPEC.read_text())


def test_check_passes_in_the_checkout():
    r = subprocess.run([sys.executable, "-m", "protocol.vectors", "--check"], capture_output=True, text=True,
                       cwd=str(vectors.SPEC.parents[1]))
    assert r.returncode == 0, r.stdout + r.stderr
