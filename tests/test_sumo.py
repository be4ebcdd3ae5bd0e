"""Cross-check against Eclipse SUMO: its `ACC` car-following model, driven through libsumo on the Fig. 2 scenario
(square-wave leader, 10 followers, 300 s at dt = 0.01 s), against accplat's davis law with the semi-implicit
update order (SUMO's default Euler update moves a vehicle with its new speed).

SUMO's ACC is the same law as davis when all three of its gain pairs (gap control, gap closing, collision
avoidance) are alpha/h on the spacing error and k on the speed difference, its desired gap is tau * v with
tau = h, its acceleration limits are a_max both ways, minGap = 0 and its safe-speed override is out of reach.
That holds while every speed stays >= 15 m/s (below, SUMO adds a standstill margin to the desired gap) and
nothing collides; the test checks both for each point before it compares. docs/sumo.md has the mapping, the
settings and what differs elsewhere.

Skipped where libsumo is not installed, except under CI=true, where a missing libsumo fails.
"""

import os

import numpy as np
import pytest

from accplat import simulate
from accplat.experiments import load_experiment

# (alpha, k): no collision and every speed in [16, 25.6] m/s over the 300 s (checked below). One with a small
# alpha and a large k, one just above the collision region of Fig. 2, and k = 0 (the gap term alone).
POINTS = [(0.5, 1.0), (2.0, 0.5), (3.0, 0.0)]
TOLERANCE = 1e-9  # [m], positions and headways
MIN_SPEED = 15.0  # [m/s]: SUMO's standstill margin max(0, min(75/v - 5, 2)) m is zero from here up
X0 = 1000.0  # [m] the leader's front at t = 0 on the SUMO road
ROAD = 20000.0  # [m] long enough for 300 s at up to 26 m/s from X0

# A single straight edge between two dead ends, written by hand (no netconvert needed).
NET_XML = """<?xml version="1.0" encoding="UTF-8"?>
<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50">
    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,{L},0.00" origBoundary="0.00,0.00,{L},0.00"
              projParameter="!"/>
    <edge id="road" from="A" to="B" priority="-1">
        <lane id="road_0" index="0" speed="50.00" length="{L}" shape="0.00,-1.60 {L},-1.60"/>
    </edge>
    <junction id="A" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-3.20"/>
    <junction id="B" type="dead_end" x="{L}" y="0.00" incLanes="road_0" intLanes="" shape="{L},-3.20 {L},0.00"/>
</net>
"""


@pytest.fixture(scope="module")
def libsumo():
    try:
        import libsumo
    except ImportError as e:
        if os.environ.get("CI") == "true":
            pytest.fail(f"libsumo is not installed, and CI must run the SUMO cross-check ({e})", pytrace=False)
        pytest.skip(f"libsumo is not installed ({e}); `make .venv/.installed` installs it from the lock")
    return libsumo


def routes_xml(model, platoon, v_lead0: float) -> str:
    """The vehicle types and the platoon at equilibrium: the leader (moved by setSpeed) and model.vehicles ACC
    followers, vehicle n's front at X0 - n (D + H) with accplat's initial headways and speeds."""
    gain_space, gain_speed = model.alpha / model.h, model.k
    gains = " ".join(f'{name}ControlGainSpace="{gain_space!r}" {name}ControlGainSpeed="{gain_speed!r}"'
                     for name in ("gap", "gapClosing"))
    gains += f' collisionAvoidanceGainSpace="{gain_space!r}" collisionAvoidanceGainSpeed="{gain_speed!r}"'
    a = f"{model.a_max!r}"
    follower = (f'<vType id="acc" carFollowModel="ACC" length="{model.D!r}" minGap="0" maxSpeed="{model.v_max!r}" '
                f'accel="{a}" decel="{a}" emergencyDecel="{a}" tau="{model.h!r}" speedFactor="1" speedDev="0" '
                f'{gains} collisionAvoidanceOverride="1e6"/>')
    leader = (f'<vType id="lead" length="{model.D!r}" minGap="0" maxSpeed="60" accel="10" decel="10" '
              f'emergencyDecel="10" speedFactor="1" speedDev="0"/>')
    vehicles = [f'<vehicle id="v0" type="lead" route="r" depart="0" departPos="{X0!r}" '
                f'departSpeed="{float(v_lead0)!r}" insertionChecks="none"/>']
    front = X0
    for n in range(1, platoon.H0.size + 1):
        front -= model.D + float(platoon.H0[n - 1])
        vehicles.append(f'<vehicle id="v{n}" type="acc" route="r" depart="0" departPos="{front!r}" '
                        f'departSpeed="{float(platoon.v0[n - 1])!r}" insertionChecks="none"/>')
    return "\n".join(["<routes>", leader, follower, '<route id="r" edges="road"/>', *vehicles, "</routes>"])


def run_sumo(libsumo, tmp_path, model, platoon, v_lead0: float, a_lead: np.ndarray, dt: float):
    """SUMO's front positions and speeds, (steps + 1, 1 + vehicles), column 0 the leader, row s at t = s dt; and
    SUMO's version string."""
    (tmp_path / "road.net.xml").write_text(NET_XML.format(L=f"{ROAD:.2f}"))
    (tmp_path / "platoon.rou.xml").write_text(routes_xml(model, platoon, v_lead0))
    libsumo.start(["sumo", "-n", str(tmp_path / "road.net.xml"), "-r", str(tmp_path / "platoon.rou.xml"),
                   "--step-length", repr(dt), "--no-step-log", "true", "--collision.action", "warn",
                   "--collision.mingap-factor", "0"])
    try:
        ids = [f"v{n}" for n in range(platoon.H0.size + 1)]
        x = np.empty((a_lead.size + 1, len(ids)))
        v = np.empty_like(x)
        libsumo.simulationStep()  # inserts the platoon: the state at t = 0
        assert set(libsumo.vehicle.getIDList()) == set(ids), "SUMO did not insert the whole platoon at t = 0"
        version = libsumo.getVersion()[1]
        libsumo.vehicle.setSpeedMode("v0", 0)  # the leader takes the given speed, no checks
        v_lead = float(v_lead0)
        for step in range(a_lead.size + 1):
            for j, vid in enumerate(ids):
                x[step, j] = libsumo.vehicle.getLanePosition(vid)
                v[step, j] = libsumo.vehicle.getSpeed(vid)
            if step == a_lead.size:
                break
            v_lead += a_lead[step] * dt  # accplat's leader speed at t + dt, the same arithmetic
            libsumo.vehicle.setSpeed("v0", v_lead)
            libsumo.simulationStep()
    finally:
        libsumo.close()
    return x, v, version


@pytest.mark.parametrize("alpha,k", POINTS, ids=[f"alpha={a}-k={k}" for a, k in POINTS])
def test_sumo_acc_matches_davis_semi_implicit(libsumo, tmp_path, alpha, k):
    exp = load_experiment("fig02", ["numerics.update_order=semi_implicit", f"model.alpha={alpha}", f"model.k={k}"])
    model, dt = exp.model, exp.numerics.dt
    platoon = simulate.platoon(exp)
    v_lead0, a_lead = simulate.leader(exp)
    ours = simulate.run_trajectory(platoon, a_lead, exp.numerics, D=model.D)
    # The point is one where the two laws are the same: no collision, speeds >= 15 m/s (no standstill margin in
    # SUMO), headways below v_max h (davis's V(H) unclipped) and below 100 m (SUMO stays in gap control).
    assert not ours["collided"]
    assert ours["v"].min() >= MIN_SPEED and ours["v"].max() < model.v_max
    assert ours["H"].max() < min(model.v_max * model.h, 100.0)

    x, v, version = run_sumo(libsumo, tmp_path, model, platoon, v_lead0, a_lead, dt)
    assert v.min() >= MIN_SPEED
    # SUMO's positions measured from the leader's start, as accplat's x; headway = leader's back - own front
    x_sumo = x - x[0, 0]
    H_sumo = x[:, :-1] - model.D - x[:, 1:]
    worst_x = np.abs(x_sumo[:, 1:] - ours["x"]).max()
    worst_H = np.abs(H_sumo - ours["H"]).max()
    assert np.abs(x_sumo[:, 0] - ours["x_lead"]).max() <= TOLERANCE
    assert worst_x <= TOLERANCE, f"positions differ by up to {worst_x:.3g} m"
    assert worst_H <= TOLERANCE, f"headways differ by up to {worst_H:.3g} m"
    print(f"alpha={alpha} k={k} {version}: max |dx| = {worst_x:.3g} m, max |dH| = {worst_H:.3g} m")
