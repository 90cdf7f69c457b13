"""Hypothesis-driven fuzzing of every frame decoder, and the regression corpus.

The decoders and oracles are ``ground.bench.fuzz``'s (``agc bench fuzz`` runs millions of
inputs): the firmware's codec with and without a key, ``protocol.host.decode``,
``UgvLink.poll`` and the firmware's ``App``.  Here hypothesis drives the same
structure-aware generator (its random source) and raw bytes; ``corpus/frames.txt`` holds
inputs that once broke something or probe an edge (the issue's triggers among them), run
through every decoder on CPython and through the codec on MicroPython.
"""

import pathlib
import shutil
import subprocess

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground.bench.fuzz import KEY, MPY_SCRIPT, Targets, chunks, make_input
from ground.infra.firmware_files import repo_root
from protocol.codec import Encoder
from protocol.sign import Auth

CORPUS = pathlib.Path(__file__).with_name("corpus") / "frames.txt"
SETTINGS = settings(max_examples=150, derandomize=True, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def corpus():
    out = []
    for line in CORPUS.read_text().splitlines():
        if line and not line.startswith("#"):
            hexs, _, why = line.partition("#")
            out.append((bytes.fromhex(hexs.strip()), why.strip()))
    return out


@pytest.mark.parametrize("data,why", corpus(), ids=[w for _, w in corpus()])
def test_corpus_breaks_no_decoder(data, why):
    import random

    tg = Targets()
    for parts in ([data], [data[i:i + 1] for i in range(len(data))], chunks(random.Random(1), data)):
        assert tg.run(data, parts) is None, why


@pytest.mark.skipif(shutil.which("micropython") is None, reason="the micropython command is not installed")
def test_corpus_breaks_no_decoder_on_micropython():
    data = "\n".join(d.hex() for d, _ in corpus()) + "\n"
    r = subprocess.run(["micropython", "-c", MPY_SCRIPT, str(repo_root())], input=data, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    line = [x for x in r.stdout.splitlines() if x.startswith("MPY ")][-1].split()
    assert int(line[1]) == len(corpus()) and int(line[2]) == 0


@SETTINGS
@given(st.randoms(use_true_random=False))
def test_structured_hostile_streams_break_no_decoder(rng):
    data = make_input(rng, Encoder(), Auth(KEY), [376000000 * 100000])
    assert Targets().run(data, chunks(rng, data)) is None


@SETTINGS
@given(st.binary(max_size=400), st.randoms(use_true_random=False))
def test_raw_bytes_break_no_decoder(data, rng):
    assert Targets().run(data, chunks(rng, data)) is None
