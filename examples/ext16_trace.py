"""Make ext16's synthetic trace: experiments/traces/ext16_synthetic.csv (docs/calibration.md).

SYNTHETIC, not measured: accplat simulates a leader and three IDM followers with the known parameters below,
samples them at 10 Hz as a CAN-bus or GNSS log would, and adds measurement noise from a fixed seed. Rerunning this
script writes the same bytes (tests/test_calibrate.py checks it).

    python examples/ext16_trace.py [OUT.csv]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from accplat import api
from accplat.claims import EXT16_SIGMA_POSITION as SIGMA_POSITION  # [m], each position, independent per sample
from accplat.claims import EXT16_SIGMA_SPEED as SIGMA_SPEED  # [m/s], each speed, independent per sample
from accplat.claims import EXT16_TRUTH as TRUTH  # the followers' IDM parameters, which ext16's claim checks

LIMITS = dict(a_max=3.0, b_max=9.0, D=5.0)  # the actuator's limits (never reached here) and the vehicle length
DURATION = 600.0  # [s]
KNOT = 10.0  # the leader's speed is linear between knots this many seconds apart
EVERY = 10  # samples every EVERY steps of dt = 0.01 s: 10 Hz
SEED = 2026


def leader_knots(rng: np.random.Generator) -> np.ndarray:
    """(time, speed) knots: a drive from 22 m/s through slowdowns almost to a stop and back to free flow, each
    change at most 1.2 m/s^2."""
    t = np.arange(0.0, DURATION + KNOT, KNOT)
    v = [22.0]
    for i in range(1, t.size):
        phase = (i // 12) % 3  # 120 s of slowing, of stop-and-go, of free driving
        target = (8.0, 2.0, 26.0)[phase] + rng.uniform(-4.0, 4.0)
        v.append(float(np.clip(target, max(v[-1] - 1.2 * KNOT, 0.5), v[-1] + 1.2 * KNOT)))
    return np.c_[t, v]


def main(out: Path) -> None:
    """Simulate, sample, add the noise, write the CSV with its provenance in # comments."""
    rng = np.random.default_rng(SEED)
    knots = leader_knots(rng)
    with tempfile.TemporaryDirectory() as tmp:
        lead = Path(tmp) / "leader.csv"
        np.savetxt(lead, knots, delimiter=",", header="time,speed", comments="", fmt="%.6f")
        # model__v0: IDM's desired speed (api.simulate's own v0 is the leader's initial speed)
        traj = api.simulate(law="idm", vehicles=3, duration=DURATION, leader="csv", trace=str(lead), every=EVERY,
                            model__v0=TRUTH["v0"], **{k: v for k, v in TRUTH.items() if k != "v0"}, **LIMITS)
    table = traj.table[["time", "vehicle", "position", "speed"]].copy()
    table["position"] += rng.normal(0.0, SIGMA_POSITION, len(table))
    table["speed"] = np.maximum(table["speed"] + rng.normal(0.0, SIGMA_SPEED, len(table)), 0.0)
    header = ["# SYNTHETIC trace, not a measurement: made by accplat (examples/ext16_trace.py) for ext16.",
              f"# leader: speed linear between knots every {KNOT:g} s; followers 1-3: idm with "
              + ", ".join(f"{k} = {v:g}" for k, v in TRUTH.items()) + "; "
              + ", ".join(f"{k} = {v:g}" for k, v in LIMITS.items()) + "; dt = 0.01 s.",
              f"# sampled at {1 / (EVERY * 0.01):g} Hz; measurement noise: position sigma {SIGMA_POSITION:g} m, "
              f"speed sigma {SIGMA_SPEED:g} m/s (clipped at 0), seed {SEED}."]
    lines = header + ["time,vehicle,position,speed"] + [
        f"{t:.2f},{int(n)},{x:.4f},{v:.4f}" for t, n, x, v in table.itertuples(index=False)]
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent.parent / "experiments" / "traces" /
         "ext16_synthetic.csv")
