"""``agc bench``: a group with one lazily imported subcommand per benchmark."""

from __future__ import annotations

import click

from ground.cli import LazyGroup

BENCHES = {
    "protocol": "ground.bench.protocol:bench_protocol",
    "firmware": "ground.bench.firmware:bench_firmware",
    "vision": "ground.bench.vision:bench_vision",
    "des": "ground.bench.des:bench_des",
    "sim": "ground.bench.sim:bench_sim",
    "campaign": "ground.bench.campaign:bench_campaign",
    "session": "ground.bench.session:bench_session",
    "mavlink": "ground.bench.mavlink:bench_mavlink",
    "hmi": "ground.bench.hmi:bench_hmi",
    "sensing": "ground.bench.sensing:bench_sensing",
    "failsafe": "ground.bench.radio:bench_failsafe",
    "signing": "ground.bench.radio:bench_signing",
    "fuzz": "ground.bench.fuzz:bench_fuzz",
    "groundframe": "ground.bench.groundframe:bench_groundframe",
}

SUMMARIES = {
    "protocol": "Frame sizes, link load, codec speed and allocation on MicroPython.",
    "firmware": "Firmware tick time and allocation on MicroPython; law accuracy.",
    "vision": "Marker tracking speed and accuracy against the naive baseline.",
    "des": "DES smoothing against a Kalman filter: speed and prediction error.",
    "sim": "The paper scenario: real-time factors, tracking and waypoint figures.",
    "campaign": "Fault-campaign throughput on 1 and 2 Dask workers and the process pool.",
    "session": "agc run's loop: frame to wire, 50 Hz jitter, stream delay (1280x720).",
    "mavlink": "MAVLink link: attitude-target rate and gaps at the vehicle, command RTT.",
    "hmi": "The web HMI in Chromium: click and E-STOP latencies, video fps, loop jitter.",
    "sensing": "The paper scenario under a real autopilot's sensing errors; latency estimate.",
    "failsafe": "Link timeout and e-stop from the wire to the PWM duty; latches from noise.",
    "signing": "Forged and replayed frames rejected; signing cost on MicroPython; link budget.",
    "fuzz": "Millions of hostile byte streams into every frame decoder: 0 crashes.",
    "groundframe": "Visual ground frame: anchor drift, clicked-waypoint error, registration time.",
}


@click.group(cls=LazyGroup, lazy=BENCHES, summaries=SUMMARIES)
def bench() -> None:
    """Benchmarks: human-readable figures, then one JSON object as the last line."""
