"""The Rerun recording (.rrd, rerun-sdk 0.41) of a replay (accplat.replay, docs/replay.md): the recorded and the
replayed platoon side by side in one road view, two lanes, and their series in two entity trees.

    road/recorded/vehicles    Boxes2D: each follower as recorded, front at its place relative to the first
                              vehicle's front (the recorded gaps and the lengths ahead summed), upper lane
    road/replayed/vehicles    the same for the replay, lower lane (from the collision on: no boxes)
    road/<lane>/leader        the first vehicle's box (amber) at [-D, 0] in each lane
    road/lanes, road/names    the lanes' edges and their names, "recorded" and "replayed"
    road/key                  the acceleration colour scale (red -a_max, white 0, blue +a_max)
    road/collision            the replay's first collision (a magenta marker), from its time on
    recorded/velocity         the recording's speeds (T, n + 1), the first vehicle first, "vehicle <number>"
    replayed/velocity         the replay's speeds (T, n)
    recorded/headway, replayed/headway   the gaps (T, n)
    error/velocity, error/headway        replayed minus recorded (T, n)
    about                     TextDocument: the replay's table

Boxes are coloured by acceleration as accplat.recording's road view colours them (recorded: the Savitzky-Golay
derivative of the recorded speed, accplat.traces.accelerations; replayed: the kernel's), on the scale of the
largest a_max of the cars' models. The recorded lane bridges a sample without a recorded gap linearly in time for
the drawing only (the scores never do). Every series goes in with one `send_columns` call, on the timeline "time"
in the file's own seconds. The recording property "accplat" (accplat.recording.read_properties) holds the
replay's inputs as `config`, its key as `config_hash`, the two trees as `runs` and the report as `replay`.
Written to a temp file, checked to read back, renamed into place (accplat.store.atomic_write_bytes).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from . import recording as rec_
from .recording import (APPLICATION_ID, LEADER_RGB, MARKER_RGB, PROPERTY, _box_length, _send_series, _time_column,
                        acceleration_colors, road_geometry, write_rrd)

LANES = ("recorded", "replayed")
# The replayed lane's centre below the recorded one's, in lane widths w (Rerun's 2D view has +y down): the two
# lanes' edges (at +-w) and the boxes' number labels below them stay clear of each other.
LANE_STEP = 4.0
# A vehicle's colour in the speed plot, the same for its recorded (thin) and replayed (broad) series: matplotlib's
# tab10, as the figure colours the followers.
TAB10_RGB = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
             (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


def fronts(gap: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(T, n): each follower's front relative to the first vehicle's front: minus the sum of the gaps and of the
    lengths of the cars ahead, through follower k."""
    return -np.cumsum(gap + lengths[None, :], axis=1)


def bridged(a: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each column with its missing values linear in time between the recorded ones (held at the ends)."""
    out = np.array(a, dtype=np.float64)
    for j in range(out.shape[1]):
        ok = np.isfinite(out[:, j])
        if ok.any() and not ok.all():
            out[:, j] = np.interp(t, t[ok], out[ok, j])
    return out


def about_markdown(report: dict) -> str:
    """The text panel: the replay's per-car table and how to read the road view."""
    head = (f"### Replay of {Path(report['trace']).name}\n\nClosed loop behind vehicle {report['leader']['number']} "
            f"({report['leader']['label']}), t_start = {report['t_start']:g} s to {report['t_end']:g} s, "
            f"dt = {report['dt']:g} s.\n\n| vehicle | law | RMSE v [m/s] | RMSE gap [m] | open loop RMSE v |\n"
            "|---|---|---|---|---|\n")
    fmt = lambda x: "-" if x is None else f"{x:.3g}"  # noqa: E731
    rows = "\n".join(f"| {v['number']} {v['label']} | {v['law']} | {fmt(v['rmse_speed'])} | {fmt(v['rmse_gap'])} | "
                     f"{fmt(v['open_loop_rmse_speed'])} |" for v in report["vehicles"])
    c = report["collision"]
    tail = (f"\n\n**collision: vehicle {c['vehicle']} at t = {c['time']:.2f} s**" if c else "\n\n**no collision**")
    return head + rows + tail + ("\n\nRoad view: the upper lane is the recording, the lower the replay; positions "
                                 "relative to the first vehicle's front (amber); boxes coloured by acceleration, "
                                 "red braking, blue accelerating.")


def blueprint(t0: float, t1: float, x_range, y_range):
    """The road view on top (beside the table), then speeds (both trees), speed errors and gap errors over the
    whole replay."""
    import rerun.blueprint as rrb

    whole = rrb.VisibleTimeRange(rec_.TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.infinite())
    axis = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.absolute(seconds=t0),
                                                 end=rrb.TimeRangeBoundary.absolute(seconds=t1)))
    plots = [rrb.TimeSeriesView(origin="/", contents=contents, name=name, time_ranges=whole, axis_x=axis)
             for name, contents in (("speed: recorded (thin) and replayed [m/s]",
                                     ["/recorded/velocity", "/replayed/velocity"]),
                                    ("speed error, replayed minus recorded [m/s]", ["/error/velocity"]),
                                    ("gap error, replayed minus recorded [m]", ["/error/headway"]))]
    road = rrb.Spatial2DView(origin="/road", name="road: recorded (upper) and replayed (lower) lane [m]",
                             visual_bounds=rrb.VisualBounds2D(x_range=list(x_range), y_range=list(y_range)))
    top = rrb.Horizontal(road, rrb.TextDocumentView(origin="/about", name="replay"), column_shares=[3, 1])
    return rrb.Blueprint(rrb.Vertical(top, *plots, row_shares=[3, 2, 2, 2]), rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"), rrb.TimePanel(state="collapsed"))


def lanes(rep) -> dict:
    """Per lane: the samples drawn (times), the followers' fronts and accelerations there; and the geometry."""
    from . import traces

    s, r = rep.series, rep.report
    t = s["time"]
    st = rep.setup
    tr = st.trace
    accel = traces.accelerations(tr)[st.samples][:, st.chain[1:]]  # here only: scipy.signal loads slowly
    lengths = np.array([tr.vehicles[st.chain[k]].length if tr.vehicles[st.chain[k]].length is not None else m.D
                        for k, m in enumerate(st.models)], dtype=np.float64)  # the car ahead of each follower
    drawn = np.all(np.isfinite(s["gap_replayed"]), axis=1)
    out = {"recorded": dict(t=t, x=fronts(bridged(s["gap_recorded"], t), lengths),
                            a=np.nan_to_num(accel)),
           "replayed": dict(t=t[drawn], x=fronts(s["gap_replayed"][drawn], lengths),
                            a=np.nan_to_num(s["accel_replayed"][drawn]))}
    D = float(st.models[0].D)
    g = road_geometry(dict(x=np.vstack([out["recorded"]["x"], out["replayed"]["x"]]),
                           x_lead=np.zeros(t.size + int(drawn.sum()))), D)
    a_max = max(float(v["a_max"]) for v in r["vehicles"])
    return dict(out, g=g, D=D, a_max=a_max)


def _send_lanes(rec, rep, geo: dict) -> None:
    """Both lanes of the road view (module docstring)."""
    import rerun as rr

    g, D, a_max = geo["g"], geo["D"], geo["a_max"]
    length, w = _box_length(D), g["w"]
    r = 0.3 * min(length, w)
    numbers = [str(v["number"]) for v in rep.report["vehicles"]]
    n = len(numbers)
    x_lo, x_hi = g["x_range"]
    for k, lane in enumerate(LANES):
        y = k * LANE_STEP * w
        d = geo[lane]
        entity = f"road/{lane}/vehicles"
        rec.log(entity, rr.Boxes2D.from_fields(half_sizes=np.tile([length / 2 - r, w / 2 - r], (n, 1)), radii=[r] * n,
                                               labels=numbers, show_labels=True, draw_order=20.0), static=True,
                strict=True)
        if d["t"].size:
            centers = np.stack([d["x"] - length / 2, np.full_like(d["x"], y)], axis=-1).reshape(-1, 2)
            rec.send_columns(entity, indexes=[_time_column(d["t"])], strict=True, columns=rr.Boxes2D.columns(
                centers=centers.astype(np.float32),
                colors=acceleration_colors(d["a"], a_max).reshape(-1, 3)).partition([n] * d["t"].size))
        rec.log(f"road/{lane}/leader", rr.Boxes2D(centers=[[-length / 2, y]], half_sizes=[[length / 2 - r, w / 2 - r]],
                                                  radii=[r], colors=[LEADER_RGB], labels=["leader"], show_labels=True,
                                                  draw_order=20.0), static=True, strict=True)
    edges = [[[x_lo, y0], [x_hi, y0]] for k in range(len(LANES)) for y0 in (k * LANE_STEP * w - w,
                                                                             k * LANE_STEP * w + w)]
    rec.log("road/lanes", rr.LineStrips2D(edges, colors=[(90, 90, 90)], draw_order=5.0), static=True, strict=True)
    name_x = x_lo + 0.04 * (x_hi - x_lo)  # inside the view: a label is centred on its point
    rec.log("road/names", rr.Points2D([[name_x, k * LANE_STEP * w - 1.6 * w] for k in range(len(LANES))],
                                      colors=[(220, 220, 220)], radii=[rr.Radius.ui_points(0.5)], labels=list(LANES),
                                      show_labels=True), static=True, strict=True)
    steps = np.linspace(-a_max, a_max, 9)
    kw = (x_hi - x_lo) / 3 / steps.size
    kr = 0.3 * min(kw, w)
    kx = name_x + (np.arange(steps.size) + 0.5) * kw  # from where the names start: its end labels stay in view
    labels = [f"{v:+.3g} m/s²" if i in (0, steps.size - 1) else "a = 0" if i == steps.size // 2 else ""
              for i, v in enumerate(steps)]
    rec.log("road/key", rr.Boxes2D(centers=np.column_stack([kx, np.full(steps.size, (LANE_STEP + 3) * w)]),
                                   half_sizes=[[kw / 2 - kr, w / 2 - kr]] * steps.size, radii=[kr] * steps.size,
                                   colors=acceleration_colors(steps, a_max), labels=labels, show_labels=True),
            static=True, strict=True)
    c = rep.report["collision"]
    d = geo["replayed"]
    if c is not None and d["t"].size:
        i = [v["number"] for v in rep.report["vehicles"]].index(c["vehicle"])
        rec.send_columns("road/collision", indexes=[_time_column([c["time"]])], strict=True,
                         columns=rr.Points2D.columns(
                             positions=[[d["x"][-1, i], LANE_STEP * w]], colors=[MARKER_RGB],
                             radii=[rr.Radius.ui_points(9.0)], labels=[f"collision: vehicle {c['vehicle']}"],
                             show_labels=[True], draw_order=[30.0]))


def _write(tmp: Path, rep, config: dict, key: str) -> None:
    """Stream the recording into `tmp` (a file sink, closed at the end)."""
    import rerun as rr
    from rerun.error_utils import RerunWarning

    s, r = rep.series, rep.report
    t = s["time"]
    geo = lanes(rep)
    rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=key or None)
    if not rec.is_enabled():
        raise RuntimeError("Rerun logging is disabled (RERUN=off?): no recording can be written")
    names = [f"vehicle {n}" for n in s["numbers"]]
    with warnings.catch_warnings():
        warnings.simplefilter("error", category=RerunWarning)  # bad data must fail the write, not vanish
        rec.save(tmp, default_blueprint=blueprint(float(t[0]), float(t[-1]), geo["g"]["x_range"],
                                                  (-2.5 * geo["g"]["w"], (LANE_STEP + 4.5) * geo["g"]["w"])))
        try:
            rec.send_recording_name(f"replay {Path(r['trace']).name}")
            rec.send_property(PROPERTY, rr.AnyValues(
                name=f"replay {Path(r['trace']).name}", config=json.dumps(config, sort_keys=True), config_hash=key,
                runs=json.dumps([{"label": lane, "entity": lane} for lane in LANES]),
                replay=json.dumps(r)))
            n = len(names) - 1
            rgb = [(200, 200, 200)] + [TAB10_RGB[i % len(TAB10_RGB)] for i in range(n)]  # the first vehicle gray
            _send_series(rec, "recorded/velocity", t, s["speed_recorded"], [], rr.SeriesLines(
                names=[f"{x} recorded" for x in names], colors=rgb, widths=[0.7] * (n + 1)))
            _send_series(rec, "replayed/velocity", t, s["speed_replayed"], [], rr.SeriesLines(
                names=[f"{x} replayed" for x in names[1:]], colors=rgb[1:], widths=[2.5] * n))
            _send_series(rec, "recorded/headway", t, s["gap_recorded"], [f"{x} recorded" for x in names[1:]])
            _send_series(rec, "replayed/headway", t, s["gap_replayed"], [f"{x} replayed" for x in names[1:]])
            for q, err in (("velocity", s["speed_replayed"] - s["speed_recorded"][:, 1:]),
                           ("headway", s["gap_replayed"] - s["gap_recorded"])):
                _send_series(rec, f"error/{q}", t, err, [], rr.SeriesLines(names=names[1:], colors=rgb[1:]))
            _send_lanes(rec, rep, geo)
            rec.log("about", rr.TextDocument(about_markdown(r), media_type=rr.MediaType.MARKDOWN), static=True,
                    strict=True)
        finally:
            rec.flush()
            rec.disconnect()  # closes the file sink: footer written, file complete


def write(path: Path, rep, config: dict, key: str) -> Path:
    """Write the recording of Replay `rep` to `path`, atomically (accplat.recording.write_rrd); `config`: the
    replay's inputs, `key` its id."""
    path = Path(path)
    T, n = rep.series["speed_replayed"].shape
    # per sample: 7 series of n values, the boxes of two lanes (centre, colour) and their times; headroom
    nbytes = T * (7 * n * 8 + 2 * n * 12 + 12 * 24) + (1 << 16)

    return write_rrd(path, nbytes, lambda tmp: _write(tmp, rep, config, key))
