"""Measured traces (accplat.traces, `accplat traces`): the readers on the shared real files (skipped, saying how to
get them, where the data directory lacks them), and on small synthetic files whose every number is known."""

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from accplat import data, traces
from accplat.cli import app
from accplat.config import ConfigError
from realdata import real

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def one_line_error(r, *words):
    """A user error: exit 2, one line starting 'error:' that contains every word, no traceback."""
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:"), r.output
    assert all(w in lines[0] for w in words), r.output
    return lines[0]


# ---------------------------------------------------------------------------------------------- the real files

# The shared README's table: file, distance setting, the cars in order (a number where it names only their count),
# time span [s].
OPENACC = [
    ("short_setting__dynamic_part10.csv", "S", ["SMART_TARGET", "MERCEDES_GLE450", "TESLA_MODELX", "AUDI_E_TRON"],
     0.1, 757.8),
    ("medium_setting__dynamic_part8.csv", "M", ["SMART_TARGET", "MERCEDES_GLE450", "TESLA_MODELX", "TESLA_MODELS",
                                           "AUDI_E_TRON"], 920.1, 1364.8),
    ("long_setting__dynamic_part2.csv", "L", ["SMART_TARGET", "BMW_I3", "MERCEDES_GLE450", "JAGUAR_I_PACE",
                                         "TESLA_MODELX", "TESLA_MODEL3"], 0.1, 514.8),
    ("short_setting__dynamic_part12.csv", "S", 11, 570.1, 699.9),
    ("mixed__dynamic_part7.csv", "S", 6, 780.0, 878.9),
]


@pytest.mark.parametrize("name,setting,cars,t0,t1", OPENACC)
def test_openacc_files_are_the_platoons_the_readme_lists(name, setting, cars, t0, t1):
    tr = traces.read(real("openacc_zalazone", name))
    labels = [v.label for v in tr.vehicles]
    assert (labels == cars) if isinstance(cars, list) else (len(labels) == cars and labels[0] == "SMART_TARGET")
    assert tr.numbers == list(range(1, len(labels) + 1))
    assert tr.time[0] == pytest.approx(t0) and tr.time[-1] == pytest.approx(t1) and tr.dt == pytest.approx(0.1)
    # the target car leads; every other car follows the one before on its recorded IVS gap
    assert tr.fittable(1) and all(not tr.fittable(n) for n in tr.numbers[1:])
    assert [v.ahead for v in tr.vehicles] == [None] + tr.numbers[:-1]
    assert {v.gap_source for v in tr.vehicles[1:]} == {"recorded"}
    assert tr.notes == (f"ACC on; distance setting {setting}",)
    assert [tr.vehicles[c].number for c in tr.chain()] == tr.numbers


def test_the_human_handling_file_keeps_only_the_cars_it_recorded():
    """part40: human driving, seven cars with speeds (vehicle 1 has none), gaps IVS2-IVS5 only: vehicles 3-6 can
    be fitted, 2, 8 and 10 not, each saying which IVS column is missing; its gaps <= 0 are counted, not fitted."""
    path = real("openacc_zalazone", "no_ACC__handling_part40.csv")
    tr = traces.read(path)
    assert tr.numbers == [2, 3, 4, 5, 6, 8, 10]
    assert [n for n in tr.numbers if not tr.fittable(n)] == [3, 4, 5, 6]
    assert tr.fittable(8) == "vehicle 8 has no recorded gap (the file has no IVS7)"
    assert tr.time[0] == pytest.approx(12643.0) and tr.time[-1] == pytest.approx(12921.0)
    assert "human driving" in tr.notes[0]
    info = traces.summary(tr, 5.0)
    by = {v["number"]: v for v in info["vehicles"]}
    assert by[3]["gaps_nonpositive"] > 0 and by[3]["gap_min"] < 0
    for n in (3, 4, 5, 6):  # no stretch a fit uses holds a gap <= 0
        gap = tr.following_gap(5.0)[:, tr.index(n)]
        for st in by[n]["stretches"]:
            rows = (tr.time >= st["t_start"] - 1e-9) & (tr.time <= st["t_end"] + 1e-9)
            assert np.all(gap[rows] > 0) and rows.sum() == st["samples"]


@pytest.fixture(scope="module")
def ared():
    return traces.read(real("ared_ring_expA"))


def test_ared_is_twenty_cars_on_a_ring_at_30_hz(ared):
    assert ared.numbers == list(range(1, 21)) and ared.road == "ring" and ared.circumference == 260.0
    assert ared.dt == pytest.approx(1 / 30) and ared.time[0] == 0.0 and ared.time[-1] == pytest.approx(416, abs=0.1)
    assert [v.ahead for v in ared.vehicles] == [20] + list(range(1, 20))
    lengths = [v.length for v in ared.vehicles]
    assert min(lengths) >= 4.4 - 1e-9 and max(lengths) <= 5.7 + 1e-9  # the README's 4.4-5.7 m
    assert ared.notes == ("the frame wraps behind vehicle 7: vehicle 8's spacing + 260 m",)
    # stops dip below zero (sensor noise): set to 0 and counted
    assert sum(ared.clipped) > 0 and np.nanmin(ared.speed) == 0.0


def test_ared_gaps_are_the_positions_modulo_the_ring(ared):
    """Each recorded spacing, the wrapped pair's unwrapped, equals x_ahead - x - L_ahead modulo the circumference
    (the lengths are read off the data): so car 8's gap is one circumference more than its file's spacing, and
    lies within its neighbours' range."""
    C = ared.circumference
    for i, v in enumerate(ared.vehicles):
        j = ared.ahead_index(i)
        from_positions = np.mod(ared.position[:, j] - ared.position[:, i] - ared.vehicles[j].length, C)
        ok = np.isfinite(ared.gap[:, i]) & np.isfinite(from_positions)
        assert ok.sum() > 0.9 * ok.size and np.allclose(ared.gap[ok, i], from_positions[ok], atol=1e-9), v.number
    median = np.nanmedian(ared.gap, axis=0)
    others = np.delete(median, 7)
    assert others.min() <= median[7] <= others.max()


def test_ared_with_an_implausible_circumference_is_refused():
    r = invoke("traces", real("ared_ring_expA"), "--circumference", "200")
    one_line_error(r, "circumference = 200 m", "car 8", "260 m")


def test_ngsim_chains_are_six_cars_named_by_their_file():
    """Every chain: six cars (the NGSIM IDs its file name lists, in order), 10 Hz from 0 s, at most 25 s, no
    sample missing; each follower's gap is Y_ahead - Y - D (no lengths in the files). A follower's stretch is the
    whole file where every gap is > 0; in two chains car 6 starts closer than D = 5 m behind car 5 (a space
    headway down to 0.3 m: a car cutting in), and its stretch starts on the first sample after its last gap <= 0."""
    folder = real("ngsim_i80_chains")
    files = sorted(folder.glob("*.csv"))
    assert len(files) == 12
    D, whole = 5.0, 0
    for f in files:
        tr = traces.read(f)
        assert [v.label for v in tr.vehicles] == [f"ID {i}" for i in f.stem.split("_")], f.name
        assert tr.numbers == list(range(1, 7)) and tr.dt == pytest.approx(0.1) and tr.time[0] == 0.0
        assert 20.0 <= tr.time[-1] <= 25.0 and not np.isnan(tr.speed).any()
        assert {v.gap_source for v in tr.vehicles[1:]} == {"positions"}
        gap = tr.following_gap(D)
        assert np.array_equal(gap[:, 1:], tr.position[:, :-1] - tr.position[:, 1:] - D)
        for c in range(1, 6):
            close = np.flatnonzero(gap[:, c] <= 0)
            first = int(close[-1]) + 1 if close.size else 0
            assert traces.stretches(tr, [c], gap) == [traces.Stretch(first, tr.time.size - 1)], (f.name, c)
            whole += not close.size
    assert whole >= 55  # of 60 followers


@pytest.mark.slow
@pytest.mark.parametrize("dataset,name,follower,source", [
    ("openacc_zalazone", "short_setting__dynamic_part10.csv", 3, "recorded"),
    ("ared_ring_expA", "", 8, "recorded"),
    ("ngsim_i80_chains", "1_11_24_44_55_54.csv", 3, "positions"),
])
def test_calibrate_fits_a_real_vehicle_behind_its_recorded_leader(tmp_path, dataset, name, follower, source):
    path = real(dataset, name)
    r = invoke("--results-dir", tmp_path, "calibrate", path, "--law", "davis", "--fit", "alpha", "--follower",
               follower, "--json")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["gap_source"] == {str(follower): source} and rep["followers"] == [follower]
    assert rep["leader"] == follower - 1 and rep["stretches"]
    assert math.isfinite(rep["rmse_gap"]) and math.isfinite(rep["parameters"]["alpha"])


# ---------------------------------------------------------------------------------------------- synthetic files


def openacc_text(rows=40, count=3, drop=None, header_extra="", meta_count=None, order=None, gap_cols=(1, 2)):
    """A small OpenACC file: `count` cars at 10 Hz from t = 100 s; Speedk = k + 0.1 t; IVSk = 10 + k + 0.01 t;
    rows listed in `drop` (data-row indices) have empty cells for vehicle 2."""
    order = order or [f"CAR{k}" for k in range(1, count + 1)]
    lines = ["Date,1,1,2020", "Vehicle_order," + ",".join(order) + ",", f"Number_of_vehicles,{meta_count or count}",
             "ACC,1", "Distance_setting,S"]
    head = ["Time"] + [f"{q}{k}" for k in range(1, count + 1) for q in ("Speed", "E", "N")] + \
           [f"IVS{k}" for k in gap_cols]
    lines.append(",".join(head) + header_extra)
    for r in range(rows):
        t = 100.0 + 0.1 * r
        cells = [f"{t:.1f}"]
        for k in range(1, count + 1):
            cells += ["" if (drop and r in drop and k == 2) else f"{k + 0.1 * t:.6f}", "0", "0"]
        cells += ["" if (drop and r in drop and k == 1) else f"{10 + k + 0.01 * t:.6f}" for k in gap_cols]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_openacc_gaps_are_the_ivs_columns_and_stretches_end_at_a_missing_sample(tmp_path):
    """Vehicle k + 1's gap is IVSk, sample for sample; a stretch ends on the sample before a missing one and the
    next starts on the sample after it, exactly."""
    drop = {20}
    tr = traces.read(write(tmp_path / "run.csv", openacc_text(rows=50, drop=drop)))
    assert tr.format == "openacc" and tr.numbers == [1, 2, 3]
    gap = tr.following_gap(5.0)
    t = tr.time
    assert np.allclose(gap[:, 2], 10 + 2 + 0.01 * t)  # vehicle 3 behind 2: IVS2
    assert np.isnan(gap[20, 1]) and np.isnan(tr.speed[20, 1])
    found = traces.stretches(tr, [1], gap, min_seconds=0.5)
    assert found == [traces.Stretch(0, 19), traces.Stretch(21, 49)]
    assert [st.seconds(tr) for st in found] == pytest.approx([1.9, 2.8])
    assert traces.stretches(tr, [1], gap, min_seconds=2.0) == [traces.Stretch(21, 49)]
    # vehicle 3's own stretch: its leader (vehicle 2) lacks sample 20
    assert traces.stretches(tr, [2], gap, min_seconds=0.5) == found


def test_a_gap_at_or_below_zero_is_not_car_following(tmp_path):
    text = openacc_text(rows=30).splitlines()
    row = text[6 + 12].split(",")
    row[-2] = "0.0"  # IVS1 at data row 12: vehicle 2 level with vehicle 1
    text[6 + 12] = ",".join(row)
    tr = traces.read(write(tmp_path / "run.csv", "\n".join(text) + "\n"))
    gap = tr.following_gap(5.0)
    assert traces.stretches(tr, [1], gap, min_seconds=0.5) == [traces.Stretch(0, 11), traces.Stretch(13, 29)]


def test_tidy_gap_column_is_used_over_positions(tmp_path):
    """With both, the recorded gap is the fit's gap (positions would give another number); without it, positions
    minus D."""
    t = np.round(np.arange(0, 3, 0.1), 10)
    rows = ["time,vehicle,position,speed,gap"]
    for k in range(t.size):
        rows.append(f"{t[k]},0,{100 + 10 * t[k]},10,")
        rows.append(f"{t[k]},1,{70 + 10 * t[k]},10,{12.5 + 0.1 * k}")
    tr = traces.read(write(tmp_path / "both.csv", "\n".join(rows)))
    assert tr.vehicles[1].gap_source == "recorded"
    assert np.allclose(tr.following_gap(5.0)[:, 1], 12.5 + 0.1 * np.arange(t.size))
    bare = "\n".join(r.rsplit(",", 1)[0] for r in rows)
    tr = traces.read(write(tmp_path / "positions.csv", bare))
    assert tr.vehicles[1].gap_source == "positions"
    assert np.allclose(tr.following_gap(5.0)[:, 1], 25.0) and np.allclose(tr.following_gap(4.0)[:, 1], 26.0)


def test_tidy_ahead_column_names_the_leader(tmp_path):
    rows = ["time,vehicle,position,speed,ahead"]
    for t in (0.0, 0.1, 0.2):
        rows += [f"{t},5,{200 + t},10,", f"{t},7,{100 + t},10,5", f"{t},9,{150 + t},10,5"]
    tr = traces.read(write(tmp_path / "ahead.csv", "\n".join(rows)))
    assert [v.ahead for v in tr.vehicles] == [None, 5, 5]
    assert np.allclose(tr.following_gap(5.0)[:, 2], 45.0)
    rows[2] = rows[2].rsplit(",", 1)[0] + ",9"  # vehicle 7 names two leaders
    r = invoke("traces", write(tmp_path / "bad.csv", "\n".join(rows)))
    one_line_error(r, "bad.csv", "'ahead'", "data row", "vehicle 7")


def test_ared_wrap_is_undone_and_lengths_read_off_the_data(tmp_path):
    """Car 1 follows car 3 across the frame's origin: its file spacing is its gap minus C; the reader adds C back,
    and reads each leader's length from position(leader) - position(follower) - spacing."""
    C, lengths = 100.0, (4.0, 5.0, 4.5)
    folder = tmp_path / "exp"
    folder.mkdir()
    t = np.arange(0, 60) / 30
    x = {1: 60 + 10 * t, 2: 30 + 10 * t, 3: 0 + 10 * t}  # car 3 at the frame's origin
    true_gap = {2: 30 - lengths[0], 3: 30 - lengths[1], 1: 40 - lengths[2]}
    ahead = {1: 3, 2: 1, 3: 2}
    for k in (1, 2, 3):
        spacing = x[ahead[k]] - x[k] - lengths[ahead[k] - 1]  # car 1's: 0 - 60 - 4.5, one circumference short
        assert k != 1 or np.allclose(spacing, true_gap[1] - C)
        speed = np.full(t.size, 10.0)
        speed[0] = -0.2 if k == 2 else 10.0
        rows = np.c_[t, speed, x[k], spacing]
        (folder / f"Vehicle_{k}_Experiment_T.csv").write_text(
            "\n".join(",".join(repr(float(v)) for v in row) for row in rows) + "\n")
    tr = traces.read(folder, traces.Options(circumference=C))
    assert tr.road == "ring" and tr.numbers == [1, 2, 3] and [v.ahead for v in tr.vehicles] == [3, 1, 2]
    assert [v.length for v in tr.vehicles] == pytest.approx(list(lengths))
    for k in (1, 2, 3):
        assert np.allclose(tr.following_gap(5.0)[:, k - 1], true_gap[k]), k
    assert tr.notes == ("the frame wraps behind vehicle 3: vehicle 1's spacing + 100 m",)
    assert tr.clipped == (0, 1, 0) and tr.speed[0, 1] == 0.0
    # a circumference that makes car 1's gap unlike the others' is refused, naming it
    r = invoke("traces", folder, "--circumference", "60")
    one_line_error(r, "circumference = 60 m", "car 1")
    # the same folder gzipped: the same trace, the same content hash
    gz = tmp_path / "gz"
    gz.mkdir()
    for p in folder.iterdir():
        (gz / f"{p.name}.gz").write_bytes(gzip.compress(p.read_bytes()))
    again = traces.read(gz, traces.Options(circumference=C))
    assert again.sha256 == tr.sha256 and np.array_equal(again.gap, tr.gap, equal_nan=True)


def test_a_gzipped_file_reads_and_hashes_as_the_plain_one(tmp_path):
    text = openacc_text()
    plain = traces.read(write(tmp_path / "run.csv", text))
    (tmp_path / "run2.csv.gz").write_bytes(gzip.compress(text.encode(), mtime=0))
    packed = traces.read(tmp_path / "run2.csv.gz")
    assert packed.sha256 == plain.sha256 == data.content_sha256(tmp_path / "run.csv")
    assert np.array_equal(packed.speed, plain.speed) and np.array_equal(packed.gap, plain.gap, equal_nan=True)


def test_traces_to_parquet_reads_back_as_the_same_trace(tmp_path):
    """`--to` writes the tidy form with the gap a fit uses and the vehicle ahead: read back it gives the same
    speeds, gaps, leaders and stretches, and its metadata names the source and its content hash."""
    src = write(tmp_path / "run.csv", openacc_text(rows=50, drop={20}))
    out = tmp_path / "run.parquet"
    r = invoke("traces", src, "--to", out, "--json", "--min-stretch", "0.5")
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    assert info["written"] == str(out) and [s["samples"] for s in info["stretches"]] == [20, 29]
    meta = json.loads(pq.read_schema(out).metadata[b"accplat.trace"])
    assert meta["source_sha256"] == data.content_sha256(src) and meta["format"] == "openacc" and meta["D"] == 5.0
    a, b = traces.read(src), traces.read(out)
    assert b.format == "tidy" and a.numbers == b.numbers and [v.ahead for v in b.vehicles] == [None, 1, 2]
    assert np.array_equal(a.time, b.time) and np.array_equal(a.speed, b.speed, equal_nan=True)
    assert np.array_equal(a.following_gap(5.0), b.following_gap(5.0), equal_nan=True)
    assert traces.stretches(a, [1, 2], a.following_gap(5.0), 0.5) == \
        traces.stretches(b, [1, 2], b.following_gap(5.0), 0.5)
    assert not list(tmp_path.glob("*.tmp*")) and not list(tmp_path.glob(".*"))


def test_span_keeps_the_samples_between_its_ends(tmp_path):
    src = write(tmp_path / "run.csv", openacc_text(rows=50))
    r = invoke("traces", src, "--json", "--span", "101:103.5", "--min-stretch", "0")
    info = json.loads(r.stdout)
    assert info["t_start"] == pytest.approx(101.0) and info["t_end"] == pytest.approx(103.5)
    assert info["samples"] == 26
    one_line_error(invoke("traces", src, "--span", "200:300"), "span = 200:300", "100 to 104.9 s")
    one_line_error(invoke("traces", src, "--span", "3:1"), "span = '3:1'", "T0 < T1")


def test_accelerations_are_exact_on_a_quadratic_speed(tmp_path):
    """A Savitzky-Golay quadratic reproduces a quadratic speed's derivative exactly, ends included; a run shorter
    than its window has none."""
    t = np.round(np.arange(0, 4, 0.1), 10)
    rows = ["time,vehicle,position,speed"]
    for k, s in enumerate(t):
        rows.append(f"{s},1,100,{float(1 + 0.5 * s + 0.1 * s * s)!r}")
        if k < 15 or 25 <= k <= 33:  # vehicle 2: a 1.4 s run, then a 0.8 s run, shorter than the 1 s window
            rows.append(f"{s},2,50,{float(2 + 0.3 * s)!r}")
    tr = traces.read(write(tmp_path / "q.csv", "\n".join(rows)))
    a = traces.accelerations(tr)
    assert np.allclose(a[:, 0], 0.5 + 0.2 * t, atol=1e-9)
    assert np.allclose(a[:15, 1], 0.3) and np.isnan(a[15:, 1]).all()


# ---------------------------------------------------------------------------------------------- bad input


def _replace_line(text: str, k: int, new: str) -> str:
    lines = text.splitlines()
    lines[k] = new
    return "\n".join(lines) + "\n"


BAD_OPENACC = [
    ("truncated row", lambda s: s.rstrip("\n").rsplit(",", 3)[0] + "\n", ["line 46", "fields", "truncated"]),
    ("counts disagree", lambda s: s.replace("Number_of_vehicles,3", "Number_of_vehicles,4"),
     ["line 2 lists 3 vehicles", "Number_of_vehicles = 4"]),
    ("column beyond N", lambda s: s.replace("IVS2", "IVS7"), ["column IVS7", "beyond Number_of_vehicles = 3"]),
    ("empty column", lambda s: "\n".join(
        ",".join(c if i != 1 or n < 6 else "" for i, c in enumerate(line.split(","))) for n, line in
        enumerate(s.splitlines())) + "\n", ["column Speed1 has no samples"]),
    ("time backwards", lambda s: _replace_line(s, 10, "100.0" + s.splitlines()[10][5:]),
     ["Time goes backwards at line 11"]),
    ("not a number", lambda s: _replace_line(s, 8, s.splitlines()[8].replace("0,0", "0,x", 1)),
     ["line 9, column 'E1' is 'x'"]),
    ("reversing", lambda s: _replace_line(s, 12, "100.6,-0.9" + s.splitlines()[12][len("100.6,1.060000"):]),
     ["vehicle 1's speed at t = 100.6 s is -0.9 m/s", ">= -0.5 m/s"]),
    ("metadata", lambda s: s.replace("ACC,1", "Cruise,1"), ["line 4 should start with 'ACC'"]),
]


@pytest.mark.parametrize("what,spoil,words", BAD_OPENACC, ids=[b[0] for b in BAD_OPENACC])
def test_a_broken_openacc_file_is_one_line_naming_where(tmp_path, what, spoil, words):
    path = write(tmp_path / "run.csv", spoil(openacc_text()))
    one_line_error(invoke("traces", path), str(path), *words)


def test_a_small_negative_speed_is_a_stop_not_an_error(tmp_path):
    text = openacc_text()
    line = text.splitlines()[12]
    tr = traces.read(write(tmp_path / "run.csv", _replace_line(text, 12, "100.6,-0.3" + line[len("100.6,1.060000"):])))
    assert tr.speed[6, 0] == 0.0 and tr.clipped == (1, 0, 0)


def test_an_unknown_format_lists_the_known_ones(tmp_path):
    path = write(tmp_path / "odd.csv", "a,b,c\n1,2,3\n")
    line = one_line_error(invoke("traces", path), "unknown format", "--format")
    assert all(f in line for f in traces.FORMATS)
    one_line_error(invoke("traces", path, "--format", "excel"), "format", "openacc")
    with pytest.raises(ConfigError, match="not UTF-8"):
        traces.read(_binary(tmp_path / "bin.csv"), traces.Options("tidy"))


def _binary(path: Path) -> Path:
    path.write_bytes(bytes(range(128, 256)))
    return path


def test_a_catalogued_file_with_other_content_is_refused(tmp_path):
    """A file named as a catalogued one, with other bytes, is refused before it is read, saying how to fetch it."""
    folder = tmp_path / "openacc_zalazone"
    folder.mkdir()
    path = write(folder / "short_setting__dynamic_part10.csv", openacc_text())
    line = one_line_error(invoke("traces", path), "content sha256", "accplat data fetch openacc_zalazone")
    assert data.content_sha256(path) in line
    # named relative to the data directory, and missing there: where it looked, and how to get it
    one_line_error(invoke("traces", "openacc_zalazone/medium_setting__dynamic_part8.csv", "--data-dir", tmp_path),
                   "not found", "accplat data fetch openacc_zalazone")
