"""Claims that can fail: every verdict in accplat.claims, on the real table of its shipped experiment, holds;
the same table doctored minimally (a collided cell flipped, a boundary moved, a vehicle reaching a_max, a region
opened) turns it. A verdict that only ever sees tables where its claim holds could be a constant.

Fig. 2's claim does not hold on the real table (a finding, tests/smoke/test_claims.py): its base here is the
real table with the 10th vehicle's peaks moved just below a_max, which holds, and the doctored ones start from it.
"""

import copy

import numpy as np
import pytest

from accplat import claims, config, stability


def holds(name, table, meta, others=None):
    v = claims.verdict(name, config.from_dict(meta["config"]), table, meta, others)
    return v["holds"], v["evidence"]


def assert_holds(name, table, meta, others=None):
    ok, evidence = holds(name, table, meta, others)
    assert ok is True, evidence


def assert_fails(name, table, meta, others=None):
    ok, evidence = holds(name, table, meta, others)
    assert ok is False, evidence


def test_every_claim_has_a_doctored_test():
    """A new claim needs its tests here: test_<name>_holds and at least one doctored table that fails."""
    tests = [n for n in globals() if n.startswith("test_")]
    missing = [n for n in claims.CLAIMS if not any(t.startswith(f"test_{n}_") and t.endswith("_fails") for t in tests)]
    assert not missing, f"claims without a doctored test: {missing}"


# --- Fig. 2: boundary above the string line; the 10th vehicle below a_max above the boundary -----------------

def _fig02_base(stored):
    t, meta = stored("fig02")
    a_max = config.from_dict(meta["config"]).model.a_max
    col = "last_vehicle_peak_abs_a_at_safe"
    t[col] = np.minimum(t[col], a_max - 1e-3)
    return t, meta, a_max


def test_fig02_real_table_fails_only_on_the_peaks(stored):
    t, meta = stored("fig02")
    assert_fails("fig02", t, meta)
    base, meta, _ = _fig02_base(stored)
    assert_holds("fig02", base, meta)


def test_fig02_boundary_below_the_line_fails(stored):
    t, meta, _ = _fig02_base(stored)
    h = config.from_dict(meta["config"]).model.h
    i = t.index[t["alpha"] >= 0.5][0]
    t.loc[i, "k_collision"] = 1 / h - t.loc[i, "alpha"] / 2 - 0.01  # one column's boundary just below the line
    assert_fails("fig02", t, meta)


def test_fig02_tenth_vehicle_reaching_a_max_fails(stored):
    t, meta, a_max = _fig02_base(stored)
    t.loc[t.index[-1], "last_vehicle_peak_abs_a_at_safe"] = a_max
    assert_fails("fig02", t, meta)


# --- Fig. 3: Eq. 4.24 predicts no collision exactly for alpha > 1/h, and the kernel agrees ------------------

def test_fig03_holds(stored):
    assert_holds("fig03", *stored("fig03"))


@pytest.mark.parametrize("where, column, value", [
    ("above", "no_collision_predicted", False),  # Eq. 4.24 fails at one alpha > 1
    ("below", "no_collision_predicted", True),   # ... or holds at one alpha < 1
    ("above", "vehicle1_collided_sim", True),    # the kernel collides at one alpha > 1
    ("below", "vehicle1_collided_sim", False),   # ... or not at one alpha < 1
])
def test_fig03_one_cell_flipped_fails(stored, where, column, value):
    t, meta = stored("fig03")
    rows = t.index[t["alpha"] > 1 + 1e-9] if where == "above" else t.index[t["alpha"] < 1 - 1e-9]
    t.loc[rows[len(rows) // 2], column] = value
    assert_fails("fig03", t, meta)


# --- Fig. 4: for alpha > 1/h the boundary is k_min to the resolution ------------------------------------------

def test_fig04_holds(stored):
    assert_holds("fig04", *stored("fig04"))


def test_fig04_boundary_moved_by_two_resolutions_fails(stored):
    t, meta = stored("fig04")
    h = config.from_dict(meta["config"]).model.h
    rows = t.index[(t["status"] == "boundary") & (t["alpha"] * h > 1)]
    i = rows[len(rows) // 2]
    t.loc[i, "boundary"] = float(stability.k_min(t.loc[i, "alpha"], h)) + 2 * meta["resolution"]
    assert_fails("fig04", t, meta)


# --- Fig. 5: xi = 0.75 collides at small tau, and is stable and collision-free somewhere -------------------

def test_fig05_holds(stored):
    assert_holds("fig05", *stored("fig05"))


def test_fig05_no_collision_at_tau_0_fails(stored):
    t, meta = stored("fig05")
    row = t[np.isclose(t["xi"], 0.75)]
    t.loc[row["tau"].idxmin(), "collided"] = False
    assert_fails("fig05", t, meta)


def test_fig05_region_closed_fails(stored):
    t, meta = stored("fig05")
    row = t.index[np.isclose(t["xi"], 0.75)]
    t.loc[row, "collided"] = True
    assert_fails("fig05", t, meta)


# --- Fig. 6: no xi row is stable and collision-free over the whole stable tau range --------------------------

def test_fig06_holds(stored):
    assert_holds("fig06", *stored("fig06"))


def test_fig06_one_row_opened_fails(stored):
    """The xi row with the fewest bad cells in the span, made stable and collision-free there."""
    t, meta = stored("fig06")
    span = t["tau"] <= t["tau"][t["string_stable"]].max()
    bad = span & ~(t["string_stable"] & ~t["collided"])
    xi = bad.groupby(t["xi"]).sum().idxmin()
    cells = t.index[bad & (t["xi"] == xi)]
    assert len(cells) > 0
    t.loc[cells, "string_stable"] = True
    t.loc[cells, "collided"] = False
    assert_fails("fig06", t, meta)


# --- Fig. 7: the xi = 0.75 region is small, not empty, and does not overlap the xi = 0 one -------------------

def _region(t, xi):
    return np.isclose(t["xi"], xi) & t["string_stable"] & ~t["collided"]


@pytest.mark.slow
def test_fig07_holds(stored):
    assert_holds("fig07", *stored("fig07"))


@pytest.mark.slow
def test_fig07_overlap_with_xi_0_fails(stored):
    t, meta = stored("fig07")
    tau, td = t.loc[_region(t, 0.75).idxmax(), ["tau", "td"]]
    i = t.index[np.isclose(t["xi"], 0.0) & np.isclose(t["tau"], tau) & np.isclose(t["td"], td)][0]
    t.loc[i, ["string_stable", "collided"]] = [True, False]
    assert_fails("fig07", t, meta)


@pytest.mark.slow
def test_fig07_empty_region_fails(stored):
    t, meta = stored("fig07")
    t.loc[_region(t, 0.75), "collided"] = True
    assert_fails("fig07", t, meta)


@pytest.mark.slow
def test_fig07_region_opened_to_a_tenth_fails(stored):
    t, meta = stored("fig07")
    panel = np.isclose(t["xi"], 0.75)
    need = int(np.ceil(0.1 * panel.sum())) - int(_region(t, 0.75).sum())
    cells = t.index[panel & ~_region(t, 0.75)][:need]
    t.loc[cells, ["string_stable", "collided"]] = [True, False]
    assert_fails("fig07", t, meta)


# --- Fig. 8: the square-wave xi = 0.75 region is larger than Fig. 7's ----------------------------------------

@pytest.mark.slow
def test_fig08_holds_against_fig07(stored):
    t, meta = stored("fig08")
    assert_holds("fig08", t, meta, {"fig07": stored("fig07")})
    assert holds("fig08", t, meta)[0] is None  # open without Fig. 7's table


@pytest.mark.slow
def test_fig08_region_no_larger_than_fig07s_fails(stored):
    t, meta = stored("fig08")
    t7, m7 = stored("fig07")
    excess = int(_region(t, 0.75).sum()) - int(_region(t7, 0.75).sum())
    assert excess > 0
    t.loc[t.index[_region(t, 0.75)][:excess], "collided"] = True  # the two regions the same size
    assert_fails("fig08", t, meta, {"fig07": (t7, m7)})


# --- Figs. 9, 10: vehicles 1, 2 reach a_max and no other; critical v_1 in (24, 25); the perturbation shrinks --

def test_fig09_holds(stored):
    assert_holds("fig09", *stored("fig09"))


@pytest.mark.parametrize("vehicle, value", [(3, True), (2, False)])
def test_fig09_a_vehicle_reaching_a_max_or_not_fails(stored, vehicle, value):
    t, meta = stored("fig09")
    t.loc[t["vehicle"] == vehicle, "reaches_a_max"] = value
    assert_fails("fig09", t, meta)


@pytest.mark.parametrize("v1", [25.01, 23.99, None])
def test_fig09_critical_speed_outside_24_25_fails(stored, v1):
    t, meta = stored("fig09")
    assert_fails("fig09", t, dict(meta, critical_v1_above=v1))


def test_fig10_holds(stored):
    assert_holds("fig10", *stored("fig10"))


def test_fig10_perturbation_growing_once_fails(stored):
    t, meta = stored("fig10")
    peaks = t.groupby("vehicle")["max_abs_dv"].first()
    t.loc[t["vehicle"] == 10, "max_abs_dv"] = peaks.loc[9] + 1e-6  # vehicle 10 just above vehicle 9
    assert_fails("fig10", t, meta)


# --- Fig. 11: the instantaneous-response region has the larger area ------------------------------------------

def test_fig11_holds(stored):
    assert_holds("fig11", *stored("fig11"))


def _shoelace(sub):
    sub = sub.sort_values("angle")
    x, y = sub["dx"].to_numpy(), sub["dv"].to_numpy()
    return 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))


def test_fig11_lagged_region_enlarged_fails(stored):
    """Variant 1's boundary scaled about the origin to 1 % more area than variant 0's."""
    t, meta = stored("fig11")
    a0, a1 = (_shoelace(t[t["variant"] == v]) for v in (0, 1))
    assert a0 > a1
    f = np.sqrt(a0 / a1 * 1.01)
    lag = t["variant"] == 1
    t.loc[lag, "dx"] *= f
    t.loc[lag, "dv"] *= f
    assert_fails("fig11", t, meta)


# --- ext01: the braking limit ----------------------------------------------------------------------------------

@pytest.mark.slow
def test_ext01_square_holds(stored):
    assert_holds("ext01_square", *stored("ext01_square"))


@pytest.mark.slow
def test_ext01_square_larger_b_max_colliding_higher_fails(stored):
    """One column where b_max = 2 collides 2 resolutions higher than the symmetric limit, below the line."""
    t, meta = stored("ext01_square")
    e = config.from_dict(meta["config"])
    sym = t[t["b_max"] == e.model.a_max].set_index("alpha")["k_collision"]
    line = (2 * (1 + e.model.xi) / e.model.h - sym.index) / 2
    ok = sym.notna() & (sym + 2 * meta["resolution"] < line)  # stays below the line: the band is untouched
    alpha = sym.index[ok.to_numpy()][0]
    i = t.index[(t["b_max"] == 2.0) & (t["alpha"] == alpha)][0]
    t.loc[i, "k_collision"] = sym.loc[alpha] + 2 * meta["resolution"]
    assert_fails("ext01_square", t, meta)


@pytest.mark.slow
def test_ext01_square_band_above_line_for_a_larger_b_max_fails(stored):
    t, meta = stored("ext01_square")
    e = config.from_dict(meta["config"])
    sym = t[t["b_max"] == e.model.a_max].set_index("alpha")["k_collision"]
    line = (2 * (1 + e.model.xi) / e.model.h - sym.index) / 2
    alpha = sym.index[(sym > line + 0.05).to_numpy()][0]  # a column with the symmetric band
    i = t.index[(t["b_max"] == 8.0) & (t["alpha"] == alpha)][0]
    t.loc[i, "k_collision"] = sym.loc[alpha]  # b_max = 8 collides there too: a band above the line
    assert_fails("ext01_square", t, meta)


def test_ext01_brake_holds(stored):
    assert_holds("ext01_brake", *stored("ext01_brake"))


def test_ext01_brake_boundary_moved_by_two_resolutions_fails(stored):
    t, meta = stored("ext01_brake")
    rows = t.index[(t["b_max"] == 4.0) & t["k_collision"].notna()]
    t.loc[rows[len(rows) // 2], "k_collision"] += 2 * meta["resolution"]
    assert_fails("ext01_brake", t, meta)


# --- ext02: the band above the line does not move with N ----------------------------------------------------

@pytest.mark.slow
def test_ext02_holds(stored):
    assert_holds("ext02", *stored("ext02"))


@pytest.mark.slow
def test_ext02_boundary_above_line_moved_for_n_100_fails(stored):
    t, meta = stored("ext02")
    i = t.index[(t["vehicles"] == 100) & (t["alpha"] == t["alpha"].max())][0]  # above the line there
    t.loc[i, "k_collision"] += 2 * meta["resolution"]
    assert_fails("ext02", t, meta)


# --- ext03: one sluggish vehicle adds collisions, and it is the one that collides --------------------------

@pytest.mark.slow
def test_ext03_holds(stored):
    assert_holds("ext03", *stored("ext03"))


@pytest.mark.slow
def test_ext03_mixed_no_worse_than_uniform_fails(stored):
    t, meta = stored("ext03")
    u = t[t["variant"] == "uniform"].set_index(["alpha", "k"])["unsafe"]
    m = t["variant"] == "mixed"
    t.loc[m, "unsafe"] = u.loc[list(zip(t.loc[m, "alpha"], t.loc[m, "k"]))].to_numpy()
    assert_fails("ext03", t, meta)


@pytest.mark.slow
def test_ext03_another_vehicle_colliding_first_fails(stored):
    t, meta = stored("ext03")
    e = config.from_dict(meta["config"])
    m = (t["variant"] == "mixed") & (t["collision_vehicle"] == e.vehicles[0].first)
    t.loc[m, "collision_vehicle"] = e.vehicles[0].first + 1
    assert_fails("ext03", t, meta)



# --- ext04: cooperative ACC --------------------------------------------------------------------------------------

@pytest.mark.slow
def test_ext04_kappa_holds(stored):
    assert_holds("ext04_kappa", *stored("ext04_kappa"))


@pytest.mark.slow
def test_ext04_kappa_no_collision_left_at_kappa_1_fails(stored):
    t, meta = stored("ext04_kappa")
    t.loc[t["kappa"] == 1.0, "k_collision"] = np.nan
    assert_fails("ext04_kappa", t, meta)


@pytest.mark.slow
def test_ext04_kappa_region_not_shrinking_with_kappa_fails(stored):
    t, meta = stored("ext04_kappa")
    t.loc[t["kappa"] == 0.5, "k_collision"] = t.loc[t["kappa"] == 0.0, "k_collision"].to_numpy() + 0.1
    assert_fails("ext04_kappa", t, meta)


@pytest.mark.slow
def test_ext04_theta_holds(stored):
    assert_holds("ext04_theta", *stored("ext04_theta"))


@pytest.mark.slow
def test_ext04_theta_region_growing_with_the_delay_fails(stored):
    t, meta = stored("ext04_theta")
    t.loc[t["theta"] == 0.5, "k_collision"] += 0.3
    assert_fails("ext04_theta", t, meta)


# --- ext05: human drivers and ACC --------------------------------------------------------------------------------

def test_ext05_holds(stored):
    assert_holds("ext05", *stored("ext05"))


def test_ext05_half_acc_damping_best_fails(stored):
    t, meta = stored("ext05")
    t.loc[t["spacing"] == 2, "last_speed_range"] = 0.1
    assert_fails("ext05", t, meta)


def test_ext05_a_collision_fails(stored):
    t, meta = stored("ext05")
    t.loc[0, "collided"] = True
    assert_fails("ext05", t, meta)


# --- ext06-ext09: the ring road ------------------------------------------------------------------------------------

def test_ext06_holds(stored):
    assert_holds("ext06", *stored("ext06"))


def test_ext06_a_critical_value_off_bandos_fails(stored):
    t, meta = stored("ext06")
    t.loc[t["vehicles"] == 30, "ring_critical"] *= 1.001
    assert_fails("ext06", t, meta)


def test_ext06_a_disturbance_growing_above_the_line_fails(stored):
    t, meta = stored("ext06")
    far = (t["vehicles"] == 22) & (t["a_ov"] > t["ring_critical"] + 0.05)
    t.loc[t.index[far][0], "measured_growth"] = 1e-4
    assert_fails("ext06", t, meta)


def test_ext07_ovm_holds(stored):
    assert_holds("ext07_ovm", *stored("ext07_ovm"))


def test_ext07_ovm_without_the_collision_fails(stored):
    t, meta = stored("ext07_ovm")
    assert_fails("ext07_ovm", t, {**meta, "collided": False})


def test_ext07_idm_holds(stored):
    assert_holds("ext07_idm", *stored("ext07_idm"))


def test_ext07_idm_a_wave_at_sugiyamas_speed_fails(stored):
    t, meta = stored("ext07_idm")
    assert_fails("ext07_idm", t, {**meta, "wave_speed_kmh": -20.5})


def test_ext07_idm_a_forward_wave_fails(stored):
    t, meta = stored("ext07_idm")
    assert_fails("ext07_idm", t, {**meta, "wave_speed_kmh": 3.0})


def test_ext08_holds(stored):
    assert_holds("ext08", *stored("ext08"))


def test_ext08_a_wave_dying_in_an_unstable_cell_fails(stored):
    t, meta = stored("ext08")
    t.loc[t.index[t["linear_growth"] > 0][0], "outcome"] = "decays"
    assert_fails("ext08", t, meta)


def test_ext08_a_collision_fails(stored):
    t, meta = stored("ext08")
    t.loc[t.index[t["outcome"] == "stop_and_go"][0], "outcome"] = "collision"
    assert_fails("ext08", t, meta)


def test_ext09_holds(stored):
    assert_holds("ext09", *stored("ext09"))


def test_ext09_a_stable_cell_colliding_fails(stored):
    t, meta = stored("ext09")
    t.loc[t.index[t["linear_growth"] < 0][0], "outcome"] = "collision"
    assert_fails("ext09", t, meta)


def test_ext09_the_limits_holding_most_waves_fails(stored):
    t, meta = stored("ext09")
    unstable = t.index[(t["linear_growth"] > 0) & (t["outcome"] == "collision")]
    t.loc[unstable[: len(unstable) // 2], "outcome"] = "stop_and_go"
    assert_fails("ext09", t, meta)


# --- ext10, ext13: noise --------------------------------------------------------------------------------------

def test_ext10_holds(stored):
    assert_holds("ext10", *stored("ext10"))


def test_ext10_a_member_quantile_below_the_noiseless_boundary_fails(stored):
    t, meta = stored("ext10")
    i = t.index[(t["alpha"] >= 0.5) & (t["status"] == "boundary") & (t["members_colliding_to_row_max"] == 0)][0]
    t.loc[i, "boundary_q05"] = t.loc[i, "k_safe"] - 0.01  # 5 % of the members with a boundary below the noiseless
    assert_fails("ext10", t, meta)


def test_ext10_a_shift_that_shrinks_with_alpha_fails(stored):
    t, meta = stored("ext10")
    cols = t.index[(t["alpha"] >= 0.5) & (t["status"] == "boundary")]
    first = cols[0]
    t.loc[cols[-1], "members_colliding_to_row_max"] = 0  # the last column's members back at a shift below the first's
    t.loc[cols[-1], ["boundary_q05", "boundary_q50"]] = t.loc[cols[-1], "k_safe"] + 0.5 * (
        t.loc[first, "boundary_q50"] - t.loc[first, "boundary"])
    assert_fails("ext10", t, meta)


def test_ext13_holds(stored):
    assert_holds("ext13", *stored("ext13"), {"ext07_idm": stored("ext07_idm")})


def test_ext13_without_the_kicked_jam_is_open(stored):
    assert holds("ext13", *stored("ext13"))[0] is None


def test_ext13_a_jam_later_than_the_kicked_one_fails(stored):
    t, meta = stored("ext13")
    ref = stored("ext07_idm")
    late = t[t["t"] >= ref[0]["t"].max() * 0.9]  # only the last tenth of the run kept: the spread starts late
    assert_fails("ext13", late.reset_index(drop=True), meta, {"ext07_idm": ref})


def test_ext13_a_wave_of_another_speed_fails(stored):
    t, meta = stored("ext13")
    assert_fails("ext13", t, {**meta, "wave_speed_kmh": 2 * meta["wave_speed_kmh"]}, {"ext07_idm": stored("ext07_idm")})


def test_ext12_holds(stored):
    assert_holds("ext12", *stored("ext12"))


def test_ext12_linear_growth_fails(stored):
    t, meta = stored("ext12")
    idm = t["law"] == "idm"
    v = t.loc[idm, "vehicle"]
    t.loc[idm, "speed_std"] = 0.1 + 0.01 * v  # straight growth: no concavity
    assert_fails("ext12", t, meta)


def test_ext12_no_growth_fails(stored):
    t, meta = stored("ext12")
    idm = t["law"] == "idm"
    t.loc[idm, "speed_std"] = t.loc[idm, "speed_std"].iloc[0]
    assert_fails("ext12", t, meta)


def test_ext12_davis_growing_fails(stored):
    t, meta = stored("ext12")
    davis = t["law"] == "davis"
    t.loc[davis, "speed_std"] = 0.04 + 0.01 * t.loc[davis, "vehicle"]
    assert_fails("ext12", t, meta)


# --- ext11: cacc over a lossy link ----------------------------------------------------------------------------

def _raise_loss(t, loss, by):
    """The members' median (and 5 %) boundary of one loss raised by `by` in every column where it has one."""
    at = np.isclose(t["loss"], loss) & t["boundary_q50"].notna()
    t.loc[at, ["boundary_q05", "boundary_q50"]] += by
    return t


def test_ext11_hold_holds(stored):
    assert_holds("ext11_hold", *stored("ext11_hold"))


def test_ext11_hold_a_region_lost_at_half_loss_fails(stored):
    t, meta = stored("ext11_hold")
    assert_fails("ext11_hold", _raise_loss(t, 0.5, 0.3), meta)


def test_ext11_hold_a_dead_link_as_good_as_a_perfect_one_fails(stored):
    t, meta = stored("ext11_hold")
    perfect = t[np.isclose(t["loss"], 0.0)]
    t.loc[np.isclose(t["loss"], 1.0), ["boundary_q50", "members_colliding_to_row_max", "members"]] = \
        perfect[["boundary_q50", "members_colliding_to_row_max", "members"]].to_numpy()
    assert_fails("ext11_hold", t, meta)


def test_ext11_degrade_holds(stored):
    assert_holds("ext11_degrade", *stored("ext11_degrade"))


def test_ext11_degrade_better_than_plain_acc_at_half_loss_fails(stored):
    t, meta = stored("ext11_degrade")
    assert_fails("ext11_degrade", _raise_loss(t, 0.5, -0.6), meta)


# --- ext14, ext15: a controller engages among noisy humans ---------------------------------------------------

def test_ext14_follower_stopper_holds(stored):
    assert_holds("ext14_follower_stopper", *stored("ext14_follower_stopper"))


def test_ext14_follower_stopper_a_cut_far_from_sterns_fails(stored):
    t, meta = stored("ext14_follower_stopper")
    meta["speed_std_reduction"] = claims.STERN_STD_REDUCTION - claims.ABOUT - 0.01
    assert_fails("ext14_follower_stopper", t, meta)


def test_ext14_follower_stopper_braking_kept_fails(stored):
    t, meta = stored("ext14_follower_stopper")
    meta["after_braking_events_per_vehicle_hour"] = 0.2 * meta["before_braking_events_per_vehicle_hour"]
    assert_fails("ext14_follower_stopper", t, meta)


def test_ext14_follower_stopper_throughput_lost_fails(stored):
    t, meta = stored("ext14_follower_stopper")
    meta["after_throughput_veh_h"] = meta["before_throughput_veh_h"] - 2 * 3600.0 / config.from_dict(
        meta["config"]).sweep.window
    assert_fails("ext14_follower_stopper", t, meta)


def test_ext14_follower_stopper_no_jam_before_fails(stored):
    t, meta = stored("ext14_follower_stopper")
    meta["before_speed_std"] = claims.JAMMED_STD / 2
    assert_fails("ext14_follower_stopper", t, meta)


def test_ext14_pi_saturation_holds(stored):
    assert_holds("ext14_pi_saturation", *stored("ext14_pi_saturation"))


def test_ext14_pi_saturation_a_cut_far_from_sterns_fails(stored):
    t, meta = stored("ext14_pi_saturation")
    meta["speed_std_reduction"] = claims.STERN_STD_REDUCTION + claims.ABOUT + 0.01
    assert_fails("ext14_pi_saturation", t, meta)


def stern_controllers(stored):
    """ext14a's and ext14c's (table, meta), the references of ext14b's claim."""
    return {name: stored(name) for name in claims.STERN_CONTROLLERS}


def test_ext14_davis_holds(stored):
    assert_holds("ext14_davis", *stored("ext14_davis"), stern_controllers(stored))


def test_ext14_davis_without_stern_s_controllers_is_open(stored):
    assert holds("ext14_davis", *stored("ext14_davis"))[0] is None
    refs = stern_controllers(stored)
    refs.pop("ext14_pi_saturation")
    assert holds("ext14_davis", *stored("ext14_davis"), refs)[0] is None


@pytest.mark.parametrize("controller", sorted(claims.STERN_CONTROLLERS))
def test_ext14_davis_better_than_a_stern_controller_fails(stored, controller):
    t, meta = stored("ext14_davis")
    refs = stern_controllers(stored)
    refs[controller][1]["speed_std_reduction"] = meta["speed_std_reduction"] - 0.01
    assert_fails("ext14_davis", t, meta, refs)


def test_ext14_davis_from_another_state_fails(stored):
    t, meta = stored("ext14_davis")
    refs = stern_controllers(stored)
    refs["ext14_follower_stopper"][1]["before_speed_std"] += 1e-12
    assert_fails("ext14_davis", t, meta, refs)


def test_ext15_holds(stored):
    assert_holds("ext15", *stored("ext15"))


def test_ext15_a_second_vehicle_adding_spread_fails(stored):
    t, meta = stored("ext15")
    one = t.index[t["controlled"] == 1][0]
    t.loc[t["controlled"] == 2, "after_speed_std"] = t.loc[one, "after_speed_std"] + 1e-3
    assert_fails("ext15", t, meta)


def test_ext15_throughput_below_the_humans_fails(stored):
    t, meta = stored("ext15")
    humans = t.loc[t["controlled"] == 0, "after_throughput_veh_h"].iloc[0]
    t.loc[t["controlled"] == 4, "after_throughput_veh_h"] = humans - 2 * 3600.0 / config.from_dict(
        meta["config"]).sweep.window
    assert_fails("ext15", t, meta)


def deep(stored, name):
    """A shipped (table, meta) whose nested metadata (a calibration's parameters, validation) a test may doctor."""
    t, meta = stored(name)
    return t, copy.deepcopy(meta)


def misfits(stored):
    """ext16's misspecified fits' (table, meta), the references of the IDM fit's claim."""
    return {name: deep(stored, name) for name in claims.EXT16_OTHERS}


def test_ext16_idm_holds(stored):
    assert_holds("ext16_idm", *stored("ext16_idm"), misfits(stored))


def test_ext16_idm_without_the_other_fits_is_open(stored):
    assert holds("ext16_idm", *stored("ext16_idm"))[0] is None


@pytest.mark.parametrize("name", ["T", "s0", "v0"])
def test_ext16_idm_a_parameter_off_the_truth_fails(stored, name):
    t, meta = deep(stored, "ext16_idm")
    meta["parameters"][name] = claims.EXT16_TRUTH[name] * (1 + 1.5 * claims.EXT16_RECOVERED)
    assert_fails("ext16_idm", t, meta, misfits(stored))


def test_ext16_idm_above_the_noise_floor_fails(stored):
    t, meta = deep(stored, "ext16_idm")
    meta["rmse_gap"] = 1.1 * np.sqrt(2.0) * claims.EXT16_SIGMA_POSITION
    assert_fails("ext16_idm", t, meta, misfits(stored))


@pytest.mark.parametrize("other", sorted(claims.EXT16_OTHERS))
def test_ext16_idm_validated_worse_than_another_law_fails(stored, other):
    t, meta = deep(stored, "ext16_idm")
    refs = misfits(stored)
    refs[other][1]["validation"]["rmse_gap"] = meta["validation"]["rmse_gap"] - 1e-6
    assert_fails("ext16_idm", t, meta, refs)


def _misfit_down_to_the_noise(stored, name):
    """A misspecified fit doctored to fit just below the misfit threshold."""
    t, meta = deep(stored, name)
    meta["rmse_gap"] = 0.99 * claims.EXT16_MISFIT * np.sqrt(2.0) * claims.EXT16_SIGMA_POSITION
    assert_fails(name, t, meta)


def test_ext16_davis_holds(stored):
    assert_holds("ext16_davis", *stored("ext16_davis"))


def test_ext16_davis_down_to_the_noise_fails(stored):
    _misfit_down_to_the_noise(stored, "ext16_davis")


def test_ext16_cacc_holds(stored):
    assert_holds("ext16_cacc", *stored("ext16_cacc"))


def test_ext16_cacc_down_to_the_noise_fails(stored):
    _misfit_down_to_the_noise(stored, "ext16_cacc")


def test_ext16_ovm_holds(stored):
    assert_holds("ext16_ovm", *stored("ext16_ovm"))


def test_ext16_ovm_down_to_the_noise_fails(stored):
    _misfit_down_to_the_noise(stored, "ext16_ovm")


def test_ext17_holds(stored):
    assert_holds("ext17", *stored("ext17"))


def test_ext17_not_reached_fails(stored):
    t, meta = deep(stored, "ext17")
    meta["reached"] = False
    assert_fails("ext17", t, meta)


def test_ext17_a_parameter_outside_its_range_fails(stored):
    t, meta = deep(stored, "ext17")
    meta["parameters"]["T"] = meta["bounds"]["T"][1] + 0.01
    assert_fails("ext17", t, meta)


# --- ext18: measured platoons; no car that the data decide is string stable --------------------------------------

def _ext18_as_found(stored, name):
    """The verdict on the real table: holds where no car is found stable (fit or data), open where none is
    decided either way."""
    t, meta = stored(name)
    fits = [c["string_stable"] for c in meta["cars"] if c["string_stable"] in (True, False)]
    data = [c["data"]["amplifies"] for c in meta["cars"] if c["data"] and c["data"]["amplifies"] in (True, False)]
    expected = None if not fits + data else (True not in fits and False not in data)
    assert holds(name, t, meta)[0] is expected


def _ext18_decided_stable(stored, name):
    """One car's fit doctored to a decided 'string stable'; or its data to a pair that attenuates."""
    t, meta = deep(stored, name)
    meta["cars"][-1]["string_stable"] = True
    assert_fails(name, t, meta)
    t, meta = deep(stored, name)
    for car in meta["cars"]:
        car["string_stable"] = "undetermined"
    meta["cars"][0]["data"] = dict(meta["cars"][0]["data"] or {}, amplifies=False)
    assert_fails(name, t, meta)


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext18_short_holds(stored):
    _ext18_as_found(stored, "ext18_short")


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext18_short_a_car_decided_stable_fails(stored):
    _ext18_decided_stable(stored, "ext18_short")


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext18_medium_holds(stored):
    _ext18_as_found(stored, "ext18_medium")


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext18_medium_a_car_decided_stable_fails(stored):
    _ext18_decided_stable(stored, "ext18_medium")


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext18_long_holds(stored):
    _ext18_as_found(stored, "ext18_long")


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext18_long_a_car_decided_stable_fails(stored):
    _ext18_decided_stable(stored, "ext18_long")


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext18_nothing_decided_is_open(stored):
    t, meta = deep(stored, "ext18_short")
    for car in meta["cars"]:
        car["string_stable"] = "undetermined"
        car["data"] = dict(car["data"] or {}, amplifies="undetermined")
    assert holds("ext18_short", t, meta)[0] is None


# --- ext19: the wave grows inside the platoon, recorded and replayed ----------------------------------------------

@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext19_holds(stored):
    assert_holds("ext19", *stored("ext19"))


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext19_a_platoon_whose_recorded_wave_does_not_grow_fails(stored):
    t, meta = deep(stored, "ext19")
    o = meta["oscillation"]
    o["recorded_rms"][-1] = 0.99 * claims.EXT19_GROWTH * o["recorded_rms"][1]
    o["replayed_rms"][-1] = o["replayed_rms"][1] * claims.EXT19_GROWTH  # the replay's growth still enough
    assert_fails("ext19", t, meta)


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext19_a_replay_that_damps_the_wave_fails(stored):
    t, meta = deep(stored, "ext19")
    o = meta["oscillation"]
    o["replayed_rms"][-1] = 0.99 * claims.EXT19_REPLAYED * o["replayed_rms"][1] * (
        o["recorded_rms"][-1] / o["recorded_rms"][1])
    assert_fails("ext19", t, meta)


# --- ext20: the fitted humans on the closed ring against the recording ------------------------------------------

def _ext20_near(stored):
    """The real table with the noisy ring of the fitted drivers doctored to the recording's mean speed."""
    t, meta = deep(stored, "ext20")
    noisy = meta["rings"][1]
    noisy["closed_ring"]["mean_speed"] = noisy["recording"]["mean_speed"]
    noisy["closed_ring"]["speed_std"] = noisy["recording"]["speed_std"]
    return t, meta, noisy


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext20_as_found(stored):
    t, meta = stored("ext20")
    rec = meta["rings"][0]["recording"]
    near = [r for r in meta["rings"][:2] if abs(r["closed_ring"]["mean_speed"] / rec["mean_speed"] - 1) <= 0.1
            and abs(r["closed_ring"]["speed_std"] / rec["speed_std"] - 1) <= 0.5 and not r["collisions"]]
    assert holds("ext20", t, meta)[0] is bool(near)


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext20_a_ring_at_the_recordings_numbers_holds(stored):
    t, meta, _ = _ext20_near(stored)
    assert_holds("ext20", t, meta)


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext20_a_ring_without_the_spread_fails(stored):
    t, meta, noisy = _ext20_near(stored)
    noisy["closed_ring"]["speed_std"] = 0.49 * noisy["recording"]["speed_std"]
    assert_fails("ext20", t, meta)


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext20_a_ring_that_collides_fails(stored):
    t, meta, noisy = _ext20_near(stored)
    noisy["collisions"] = 1
    assert_fails("ext20", t, meta)


@pytest.mark.slow  # fits measured platoons: minutes (make test only)
def test_ext20_the_controller_does_not_count_fails(stored):
    t, meta = deep(stored, "ext20")
    controlled = meta["rings"][-1]
    controlled["closed_ring"].update(mean_speed=controlled["recording"]["mean_speed"],
                                     speed_std=controlled["recording"]["speed_std"])
    controlled["collisions"] = 0
    for r in meta["rings"][:2]:
        r["closed_ring"]["mean_speed"] = 2 * r["recording"]["mean_speed"]
    assert_fails("ext20", t, meta)
