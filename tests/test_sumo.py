"""Cross-checks against Eclipse SUMO, driven through libsumo, each against accplat with the semi-implicit update
order (SUMO's default Euler update moves a vehicle with its new speed):

1. SUMO's `ACC` car-following model on the Fig. 2 scenario (square-wave leader, 10 followers, 300 s at
   dt = 0.01 s) against accplat's davis law. SUMO's ACC is the same law as davis when all three of its gain pairs
   (gap control, gap closing, collision avoidance) are alpha/h on the spacing error and k on the speed
   difference, its desired gap is tau * v with tau = h, its acceleration limits are a_max both ways, minGap = 0
   and its safe-speed override is out of reach. That holds while every speed stays >= 15 m/s (below, SUMO adds a
   standstill margin to the desired gap) and nothing collides; the test checks both for each point before it
   compares.
2. SUMO's `IDM` behind the same square-wave leader against accplat's idm law (Treiber's published parameters),
   with minGap = s0 and accplat's braking limit b_max raised to 9 m/s^2 so that neither tool's bounds act.
3. The same IDM drivers on a ring: ext07_idm (22 vehicles on 230 m, Sugiyama's circuit, 900 s at dt = 0.01 s)
   on a hand-written four-edge SUMO loop, compared until a vehicle first comes to rest; what SUMO does with a
   standing vehicle differs (a speed below 1e-6 m/s is set to 0), and the test checks that this is where the two
   part.

docs/sumo.md has the mappings, the settings, the measured differences and what differs elsewhere.

Skipped where libsumo is not installed, except under CI=true, where a missing libsumo fails. The whole file is
marked slow by tests/conftest.py (SLOW_PATHS): its six cases take about 16 s, 11 s of it the ring's 900 s.
"""

import os
import tomllib

import numpy as np
import pytest

from accplat import catalog, config, simulate
from accplat.experiments import load_experiment

# (alpha, k): no collision and every speed in [16, 25.6] m/s over the 300 s (checked below). One with a small
# alpha and a large k, one just above the collision region of Fig. 2, and k = 0 (the gap term alone).
POINTS = [(0.5, 1.0), (2.0, 0.5), (3.0, 0.0)]
TOLERANCE = 1e-9  # [m], positions and headways
MIN_SPEED = 15.0  # [m/s]: SUMO's standstill margin max(0, min(75/v - 5, 2)) m is zero from here up
X0 = 1000.0  # [m] the leader's front at t = 0 on the SUMO road
ROAD = 20000.0  # [m] long enough for 300 s at up to 26 m/s from X0

IDM_DTS = (0.01, 0.1)  # [s]: Fig. 2's step, and a coarse one where the update order's O(dt) effect is 10x larger
IDM_B_MAX = 9.0  # [m/s^2]: accplat's braking limit, out of reach (the idm runs brake at up to 1.06 m/s^2)
# The ring in SUMO: four edges on a 62.5 m x 52.5 m rectangle, 230 m around (ext07_idm's circumference); each
# length is exact in binary, and 62.5, 115 and 177.5 m lie within 0.25 m of a whole number of the uniform flow's
# 230/22 m spacing, so with s = 0 in a gap every edge boundary is in a gap too (checked in the test).
RING_EDGES = (62.5, 52.5, 62.5, 52.5)  # [m]
RING_REPEAT = 20  # the route's repeats: 900 s at the ring's speeds (below 5 m/s) is under 9 laps
SUMO_NUMERICAL_EPS = 1e-3  # SUMO's NUMERICAL_EPS (src/config.h.cmake); see the ring test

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


def acc_type(model) -> str:
    """SUMO's ACC as davis (docs/sumo.md): every gain pair alpha/h and k, tau = h, limits a_max, minGap 0."""
    gain_space, gain_speed = model.alpha / model.h, model.k
    gains = " ".join(f'{name}ControlGainSpace="{gain_space!r}" {name}ControlGainSpeed="{gain_speed!r}"'
                     for name in ("gap", "gapClosing"))
    gains += f' collisionAvoidanceGainSpace="{gain_space!r}" collisionAvoidanceGainSpeed="{gain_speed!r}"'
    a = f"{model.a_max!r}"
    return (f'<vType id="follower" carFollowModel="ACC" length="{model.D!r}" minGap="0" '
            f'maxSpeed="{model.v_max!r}" accel="{a}" decel="{a}" emergencyDecel="{a}" tau="{model.h!r}" '
            f'speedFactor="1" speedDev="0" {gains} collisionAvoidanceOverride="1e6"/>')


def idm_type(model, dt: float) -> str:
    """SUMO's IDM as accplat's idm (docs/sumo.md): minGap = s0 (SUMO subtracts it from the gap and adds it back
    inside the IDM term), maxSpeed = v0 (the lane's 50 m/s is higher), accel = a, decel = b, tau = T, delta, one
    Euler sub-step per step (`stepping` is the sub-step's length in seconds), emergencyDecel = accplat's b_max."""
    return (f'<vType id="follower" carFollowModel="IDM" length="{model.D!r}" minGap="{model.s0!r}" '
            f'maxSpeed="{model.v0!r}" accel="{model.a_idm!r}" decel="{model.b_idm!r}" '
            f'emergencyDecel="{model.b_max!r}" tau="{model.T!r}" delta="{model.delta!r}" stepping="{float(dt)!r}" '
            f'speedFactor="1" speedDev="0"/>')


def routes_xml(model, platoon, v_lead0: float, follower: str) -> str:
    """The vehicle types and the platoon at equilibrium: the leader (moved by setSpeed) and model.vehicles
    followers of the vType `follower` (id "follower"), vehicle n's front at X0 - n (D + H) with accplat's initial
    headways and speeds."""
    leader = (f'<vType id="lead" length="{model.D!r}" minGap="0" maxSpeed="60" accel="10" decel="10" '
              f'emergencyDecel="10" speedFactor="1" speedDev="0"/>')
    vehicles = [f'<vehicle id="v0" type="lead" route="r" depart="0" departPos="{X0!r}" '
                f'departSpeed="{float(v_lead0)!r}" insertionChecks="none"/>']
    front = X0
    for n in range(1, platoon.H0.size + 1):
        front -= model.D + float(platoon.H0[n - 1])
        vehicles.append(f'<vehicle id="v{n}" type="follower" route="r" depart="0" departPos="{front!r}" '
                        f'departSpeed="{float(platoon.v0[n - 1])!r}" insertionChecks="none"/>')
    return "\n".join(["<routes>", leader, follower, '<route id="r" edges="road"/>', *vehicles, "</routes>"])


def run_sumo(libsumo, tmp_path, model, platoon, v_lead0: float, a_lead: np.ndarray, dt: float, follower: str):
    """SUMO's front positions and speeds, (steps + 1, 1 + vehicles), column 0 the leader, row s at t = s dt; and
    SUMO's version string. The followers are of the vType `follower`."""
    (tmp_path / "road.net.xml").write_text(NET_XML.format(L=f"{ROAD:.2f}"))
    (tmp_path / "platoon.rou.xml").write_text(routes_xml(model, platoon, v_lead0, follower))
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

    x, v, version = run_sumo(libsumo, tmp_path, model, platoon, v_lead0, a_lead, dt, acc_type(model))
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


def fig02_idm(overrides: list[str]):
    """Fig. 2's scenario (the square-wave leader of Fig. 1, 10 followers from equilibrium, 300 s at dt = 0.01 s)
    with idm drivers at their published parameters, resolved and validated as one run. `load_experiment("fig02",
    ["model.law=idm"])` is refused: the file sets davis's h and v_max and sweeps alpha and k, so those go first."""
    raw = tomllib.loads(catalog.find("fig02").path.read_text(encoding="utf-8"))
    raw["kind"] = "single"
    del raw["sweep"]
    for key in ("h", "v_max"):
        del raw["model"][key]
    return config.resolve(config.apply_overrides(raw, ["model.law=idm", *overrides]), "fig02")


@pytest.mark.parametrize("dt", IDM_DTS, ids=[f"dt={dt}" for dt in IDM_DTS])
def test_sumo_idm_matches_idm_semi_implicit(libsumo, tmp_path, dt):
    exp = fig02_idm(["numerics.update_order=semi_implicit", f"model.b_max={IDM_B_MAX}", f"numerics.dt={dt}"])
    model = exp.model
    platoon = simulate.platoon(exp)
    v_lead0, a_lead = simulate.leader(exp)  # the square wave at a_max = 1 m/s^2, as in Fig. 2
    ours = simulate.run_trajectory(platoon, a_lead, exp.numerics, D=model.D)
    # The same law in both: no collision; accplat's clip [-b_max, a_max] never reached (at the default
    # b_max = a_max = 1 m/s^2 it would act, and SUMO has no bound there: its braking bound is never below
    # decel = b); SUMO's bounds (v + accel dt with accel = a, v0, emergencyDecel = b_max) are then out of reach
    # too, as the IDM's command stays below a; and no speed reaches accplat's floor at 0.
    assert not ours["collided"]
    assert -model.b_max < ours["a"].min() and ours["a"].max() < min(model.a_max, model.a_idm)
    assert ours["v"].min() > 0.0 and ours["v"].max() < model.v0

    x, v, version = run_sumo(libsumo, tmp_path, model, platoon, v_lead0, a_lead, dt, idm_type(model, dt))
    x_sumo = x - x[0, 0]
    H_sumo = x[:, :-1] - model.D - x[:, 1:]
    worst_x = np.abs(x_sumo[:, 1:] - ours["x"]).max()
    worst_H = np.abs(H_sumo - ours["H"]).max()
    worst_v = np.abs(v[:, 1:] - ours["v"]).max()
    assert np.abs(x_sumo[:, 0] - ours["x_lead"]).max() <= TOLERANCE
    assert worst_x <= TOLERANCE, f"positions differ by up to {worst_x:.3g} m"
    assert worst_H <= TOLERANCE, f"headways differ by up to {worst_H:.3g} m"
    print(f"idm dt={dt} {version}: max |dx| = {worst_x:.3g} m, max |dH| = {worst_H:.3g} m, "
          f"max |dv| = {worst_v:.3g} m/s, accelerations {ours['a'].min():.4g} to {ours['a'].max():.4g} m/s^2")


def ring_net_xml() -> str:
    """The ring's network, by hand (no netconvert): edges e0..e3 counter-clockwise round the rectangle of
    RING_EDGES, each of one lane whose `length` is the edge's (SUMO measures positions by it), joined at priority
    junctions of one connection each and no internal lanes."""
    w, h = RING_EDGES[0], RING_EDGES[1]
    nodes = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
    # each lane 1.6 m to the right of its edge (drawing only)
    shapes = [f"0.00,-1.60 {w:.2f},-1.60", f"{w + 1.6:.2f},0.00 {w + 1.6:.2f},{h:.2f}",
              f"{w:.2f},{h + 1.6:.2f} 0.00,{h + 1.6:.2f}", f"-1.60,{h:.2f} -1.60,0.00"]
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<net version="1.20" junctionCornerDetail="5">',
             f'    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,{w:.2f},{h:.2f}" '
             f'origBoundary="0.00,0.00,{w:.2f},{h:.2f}" projParameter="!"/>']
    for k, length in enumerate(RING_EDGES):
        lines += [f'    <edge id="e{k}" from="n{k}" to="n{(k + 1) % 4}" priority="-1">',
                  f'        <lane id="e{k}_0" index="0" speed="50.00" length="{length:.2f}" shape="{shapes[k]}"/>',
                  '    </edge>']
    for k, (x, y) in enumerate(nodes):
        corners = " ".join(f"{x + dx:.2f},{y + dy:.2f}" for dx, dy in ((-3.2, -3.2), (3.2, -3.2), (3.2, 3.2),
                                                                       (-3.2, 3.2)))
        lines += [f'    <junction id="n{k}" type="priority" x="{x:.2f}" y="{y:.2f}" incLanes="e{(k - 1) % 4}_0" '
                  f'intLanes="" shape="{corners}">',
                  '        <request index="0" response="0" foes="0" cont="0"/>', '    </junction>']
    lines += [f'    <connection from="e{k}" to="e{(k + 1) % 4}" fromLane="0" toLane="0" dir="l" state="M"/>'
              for k in range(4)]
    return "\n".join([*lines, "</net>", ""])


def run_sumo_ring(libsumo, tmp_path, model, edge, pos, v0, steps: int, dt: float):
    """SUMO's ring positions (the edge's offset + the lane position) and speeds, (steps + 1, vehicles), row s at
    t = s dt, accplat's vehicle n in column n - 1; and SUMO's version string. Vehicle n starts at lane position
    pos[n - 1] of edge e{edge[n - 1]} at speed v0[n - 1], on the route that loops from its edge."""
    offsets = np.cumsum((0.0, *RING_EDGES[:-1]))
    routes = [f'<route id="r{k}" edges="{" ".join(f"e{(k + j) % 4}" for j in range(4))}" repeat="{RING_REPEAT}"/>'
              for k in range(4)]
    vehicles = [f'<vehicle id="v{n + 1}" type="follower" route="r{edge[n]}" depart="0" '
                f'departPos="{float(pos[n])!r}" departSpeed="{float(v0[n])!r}" insertionChecks="none"/>'
                for n in range(len(pos))]
    (tmp_path / "ring.net.xml").write_text(ring_net_xml())
    (tmp_path / "ring.rou.xml").write_text("\n".join(["<routes>", idm_type(model, dt), *routes, *vehicles,
                                                      "</routes>"]))
    libsumo.start(["sumo", "-n", str(tmp_path / "ring.net.xml"), "-r", str(tmp_path / "ring.rou.xml"),
                   "--step-length", repr(dt), "--no-step-log", "true", "--collision.action", "warn",
                   "--collision.mingap-factor", "0", "--time-to-teleport", "-1"])
    try:
        ids = [f"v{n + 1}" for n in range(len(pos))]
        offset = {f"e{k}": offsets[k] for k in range(4)}
        s = np.empty((steps + 1, len(ids)))
        v = np.empty_like(s)
        libsumo.simulationStep()  # inserts the vehicles: the state at t = 0
        assert set(libsumo.vehicle.getIDList()) == set(ids), "SUMO did not insert every vehicle at t = 0"
        version = libsumo.getVersion()[1]
        for step in range(steps + 1):
            for j, vid in enumerate(ids):
                s[step, j] = offset[libsumo.vehicle.getRoadID(vid)] + libsumo.vehicle.getLanePosition(vid)
                v[step, j] = libsumo.vehicle.getSpeed(vid)
            if step < steps:
                libsumo.simulationStep()
    finally:
        libsumo.close()
    return s, v, version


def test_sumo_idm_ring_matches_semi_implicit(libsumo, tmp_path):
    exp = load_experiment("ext07_idm", ["numerics.update_order=semi_implicit"])
    model, L, dt = exp.model, exp.road.length, exp.numerics.dt
    assert sum(RING_EDGES) == L
    platoon = simulate.platoon(exp)
    _, count = simulate.leader(exp)  # on a ring: zeros that count the steps
    ours = simulate.run_trajectory(platoon, count, exp.numerics, every=1, D=model.D)
    # The same law in both: no collision, accplat's clip [-9, 3] m/s^2 never reached (nor SUMO's accel = a)
    assert not ours["collided"]
    assert -model.b_max < ours["a"].min() and ours["a"].max() < min(model.a_max, model.a_idm)

    # SUMO's ring coordinate s = x - shift (mod L), accplat's x shifted so that s = 0 is mid-gap ahead of vehicle
    # 1; every vehicle, front at s and back at s - D, lies wholly on one edge at t = 0.
    shift = float(platoon.H0[0]) / 2
    offsets = np.cumsum((0.0, *RING_EDGES[:-1]))
    s0 = np.mod(ours["x"][0] - shift, L)
    edge = np.searchsorted(offsets, s0, side="right") - 1
    pos = s0 - offsets[edge]
    assert (pos > model.D).all() and (pos < np.array(RING_EDGES)[edge]).all()

    s, v, version = run_sumo_ring(libsumo, tmp_path, model, edge, pos, platoon.v0, count.size, dt)
    x_sumo = np.mod(s + shift, L)
    dx = np.abs(np.mod(x_sumo - ours["x"] + L / 2, L) - L / 2)  # ring positions, modulo L
    H_sumo = np.mod(np.roll(s, 1, axis=1) - model.D - s, L)  # vehicle 1 follows vehicle 22
    dH = np.abs(H_sumo - ours["H"])
    dv = np.abs(v - ours["v"])
    # Compared while no vehicle is at rest: the first rest is at the same step in both (890.44 s)
    rest_ours = int(np.flatnonzero((ours["v"] == 0.0).any(axis=1))[0])
    rest_sumo = int(np.flatnonzero((v == 0.0).any(axis=1))[0])
    assert rest_ours == rest_sumo, f"first rest at {rest_ours * dt:.2f} s in accplat, {rest_sumo * dt:.2f} s in SUMO"
    moving = slice(0, rest_ours)
    worst_x, worst_H, worst_v = dx[moving].max(), dH[moving].max(), dv[moving].max()
    assert worst_x <= TOLERANCE, f"ring positions differ by up to {worst_x:.3g} m"
    assert worst_H <= TOLERANCE, f"headways differ by up to {worst_H:.3g} m"
    # Where they part, after it: SUMO sets a new speed below NUMERICAL_EPS_SPEED = 0.1 * NUMERICAL_EPS * dt
    # (1e-6 m/s here) to 0 (MSVehicle::executeMove), where accplat lets a standing vehicle start with it. The
    # first speed that differs by more than 1e-9 m/s is such a start: SUMO still at 0, accplat just above.
    row, n = np.argwhere(dv > 1e-9)[0]
    assert row > rest_ours and v[row, n] == 0.0 and 0.0 < ours["v"][row, n] < 0.1 * SUMO_NUMERICAL_EPS * dt
    print(f"ring {version}: first rest t = {rest_ours * dt:.2f} s; before it max |dx| = {worst_x:.3g} m, "
          f"max |dH| = {worst_H:.3g} m, max |dv| = {worst_v:.3g} m/s; they part at t = {row * dt:.2f} s (vehicle "
          f"{n + 1}: SUMO 0, accplat {ours['v'][row, n]:.3g} m/s), by t = {count.size * dt:.0f} s max |dx| = "
          f"{dx.max():.3g} m, max |dH| = {dH.max():.3g} m")
