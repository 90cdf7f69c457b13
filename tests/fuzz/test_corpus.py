"""Replay the fuzzing corpus: every input that ever reached a new path of a parser, or
crashed one, goes through the same target as in ``tools/fuzz.py`` on every test run."""

from __future__ import annotations

import importlib.util
import random
from pathlib import Path

import pytest

_TOOL = Path(__file__).resolve().parents[2] / "tools" / "fuzz.py"
_spec = importlib.util.spec_from_file_location("agc_fuzz_tool", _TOOL)
fuzz = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fuzz)

CASES = [(t, p) for t in fuzz.TARGETS for p in fuzz.corpus_files(t)]


def test_every_target_has_a_corpus():
    assert set(fuzz.TARGETS) == {t for t, _ in CASES}


@pytest.mark.parametrize("target, path", CASES, ids=[f"{t}/{p.name}" for t, p in CASES])
def test_corpus_input_is_accepted_or_refused_with_one_clear_error(target, path):
    fuzz.TARGETS[target](path.read_bytes())


@pytest.mark.parametrize("target", sorted(fuzz.TARGETS))
def test_mutated_corpus_inputs_never_crash(target):
    # A few hundred cheap mutations per target on every run (the millions are the
    # tool's job): flipped, dropped and duplicated bytes of the seed files.
    rng = random.Random(target)
    seeds = [p.read_bytes() for p in fuzz.corpus_files(target)] or [b""]
    for _ in range(150):
        b = bytearray(rng.choice(seeds))
        for _ in range(rng.randint(1, 4)):
            op = rng.random()
            i = rng.randrange(len(b) + 1)
            if op < 0.4 and b:
                b[min(i, len(b) - 1)] ^= 1 << rng.randrange(8)
            elif op < 0.7:
                del b[i:i + rng.randint(1, 8)]
            else:
                b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        fuzz.TARGETS[target](bytes(b))


def test_a_vehicle_sending_nan_or_a_zero_quaternion_does_not_disturb_the_attitude_kept():
    h = fuzz._mavlink_link()
    link = h["link"]
    fuzz.TARGETS["mavlink"]((fuzz.CORPUS / "mavlink" / "heartbeat-attitude.bin").read_bytes())
    good = link.latest_attitude
    assert good is not None and abs(good.yaw) > 0  # 0.5 rad NED yaw, converted to ENU
    before = dict(link.rejected)
    for name in ("zero-quaternion.bin", "attitude-nan.bin"):
        fuzz.TARGETS["mavlink"]((fuzz.CORPUS / "mavlink" / name).read_bytes())
    assert link.latest_attitude == good
    assert link.rejected.get("ATTITUDE_QUATERNION", 0) > before.get("ATTITUDE_QUATERNION", 0)
    assert link.rejected.get("ATTITUDE", 0) > before.get("ATTITUDE", 0)
