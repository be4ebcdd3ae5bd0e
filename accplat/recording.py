"""Headless Rerun recordings (.rrd) of platoon runs, meant to be opened and watched, and a reader for them.

A recording holds, for each run (`<label>` is the run's label reduced to characters an entity path takes
unescaped, see `entity_label`; the original labels are kept in the properties):

    runs/<label>/velocity         v   (T, N)  "vehicle 1" ... "vehicle N"
    runs/<label>/acceleration     a   (T, N)
    runs/<label>/headway          H   (T, N)
    runs/<label>/position         x   (T, N)
    runs/<label>/leader_velocity  v_lead (T,) one series, "leader" (open road only: a ring has no leader)
    runs/<label>/velocity_q05     an ensemble's run (Run.band): the 5 % and 95 % quantiles of each vehicle's speed
    runs/<label>/velocity_q95     over its members at each time (T, N), drawn in the velocity plot
    runs/<label>/headway_zero     the line H = 0 (Eq. 3.1's collision level) across the run
    runs/<label>/road/vehicles    Boxes2D: vehicle n spans [x_n - D, x_n] relative to the leader's front,
                                  coloured by acceleration (diverging, saturating at +-a_max), labelled n
    runs/<label>/road/leader      the leader's box (amber), fixed at [-D, 0]
    runs/<label>/road/collision   a marker at the first collision (from its time on), when there is one
    runs/<label>/ring/...         in place of road/ for a run on a ring (Run.ring_length > 0), see `ring_xy`:
        ring/circuit              LineStrips2D: the circuit, a circle of circumference L (radius L / 2 pi)
        ring/start                LineStrips2D: a tick just outside the road where x = 0 (angle 0), "x = 0"
        ring/vehicles             LineStrips2D: vehicle n as a thick arc (a box bent to the circle, the line's
                                  width its width) over [x_n - D, x_n] at angle 2 pi x / L, coloured by speed
                                  (viridis from 0 to the run's top speed), labelled n
        ring/key, ring/key_text   Boxes2D, Points2D: the speed scale and its words, inside the circle
        ring/collision            Points2D: a marker at the colliding vehicle's front from the collision on
    runs/<label>/events           TextLog: the first collision; the moments |a| reaches a_max (if asked)
    runs/<label>/saturation       those moments as points on the acceleration plot
    runs/<label>/about            TextDocument: the run's parameters and its first collision
    map, map_key                  optional Points2D of a figure's map (hover shows parameters and verdict)
                                  and a key of its verdict classes

on one timeline "time" (a duration, seconds of simulated time). Every time series goes in with one
`send_columns` call, never a per-step loop. On a ring (vehicle 1 follows vehicle N, nobody is scripted)
`position` is each vehicle's place around the ring in [0, L) and there is no leader: no leader box, no
leader_velocity series (vehicle 1's speed is the velocity series "vehicle 1").

The resolved config (canonical JSON) and its hash are stored as the recording property "accplat"
(entity /__properties/accplat); `read_properties` gets them back. A default blueprint (one tab per run: road
view, or ring view for a ring run, parameters, events, and velocity/acceleration/headway plots over the whole
run; the map beside them) travels in the same file.

The file is written to a temp file in the target directory, checked to read back, then renamed into place
(`store.atomic_write_bytes`), so no partial .rrd ever sits under the final name.

`rerun` is imported inside the functions only: importing accplat never imports it.
"""

from __future__ import annotations

import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .store import atomic_write_bytes

APPLICATION_ID = "accplat"
TIMELINE = "time"
PROPERTY = "accplat"  # recording property name: entity /__properties/accplat
QUANTITIES = (  # entity name, trajectory key, blueprint title
    ("velocity", "v", "velocity [m/s]"),
    ("acceleration", "a", "acceleration [m/s²]"),
    ("headway", "H", "headway [m]"),
    ("position", "x", "position [m]"),
)
PLOTTED = ("velocity", "acceleration", "headway")  # the default blueprint's plots per run
SCALARS = "Scalars:scalars"
COLLISION_RGB = (220, 40, 40)
SAFE_RGB = (150, 150, 150)
MARKER_RGB = (255, 0, 255)  # the collision marker and saturation points: outside the acceleration scale
LEADER_RGB = (255, 176, 0)
# Diverging acceleration scale (ColorBrewer RdBu end and middle colours): -a_max red, 0 near-white, +a_max blue.
BRAKE_RGB, ZERO_RGB, ACCEL_RGB = (178, 24, 43), (247, 247, 247), (33, 102, 172)
CLASS_RGB = (SAFE_RGB, COLLISION_RGB, (70, 140, 230), LEADER_RGB, (60, 170, 90))  # map classes, in order
# Sequential speed scale of the ring view: matplotlib's viridis at 0, 1/8, ..., 1 (perceptually uniform, readable in
# gray and by the colour-blind), interpolated linearly: 0 m/s dark purple, the run's top speed yellow.
VIRIDIS_RGB = ((68, 1, 84), (71, 45, 123), (59, 82, 139), (44, 114, 142), (33, 145, 140), (40, 174, 128),
               (94, 201, 98), (173, 220, 48), (253, 231, 37))
RING_RGB = (110, 110, 110)  # the circuit
TEXT_RGB = (220, 220, 220)  # the ring view's own words (x = 0, the speed key)
ARC_POINTS = 5  # points per vehicle's arc in the ring view
CIRCLE_POINTS = 361  # points of the circuit's polyline (one per degree, closed)
SATURATED = 1 - 1e-9  # |a| >= a_max * SATURATED counts as at the limit (the clip leaves a = +-a_max exactly)


@dataclass(frozen=True)
class Collision:
    """A run's first collision (Eq. 3.1: H_n <= threshold): when, which follower (1-based), how deep (its
    smallest headway)."""

    time: float
    vehicle: int
    headway: float


@dataclass(frozen=True)
class Run:
    """One run to record. The caller says what the run is (`params`, shown in its text panel) and how it
    ended (`collision`, None if it did not collide): the recording does not guess either from the samples.

    a_max sets the colour scale of the road view (saturating at +-a_max) and the saturation events; D is the
    length of a vehicle's box. `saturation` logs the moments a vehicle's |a| reaches a_max (Figs. 3, 9).
    ring_length > 0: the run is on a ring of that circumference [m] (traj from a ring platoon: x wrapped into
    [0, L), no leader); it is drawn as a ring view, coloured by speed, instead of the road view."""

    label: str  # e.g. "alpha=2.00,k=0.830 (safe)"; used (sanitised) in entity paths and as the tab name
    traj: dict  # as returned by accplat.simulate.run_trajectory
    params: dict
    collision: Collision | None
    a_max: float
    D: float
    saturation: bool = False
    ring_length: float = 0.0  # the ring's circumference [m]; 0: the open road behind a leader
    band: dict | None = None  # an ensemble's speed quantiles at traj["t"]: {"q05", "q95": (T, N), "members": M}


def kernel_collision(traj: dict) -> Collision | None:
    """A trajectory's first collision as the kernel found it at every step (accplat.simulate.run_trajectory:
    time and 1-based vehicle), with that vehicle's smallest headway in the run as its depth; None if none."""
    if not traj["collided"]:
        return None
    n = int(traj["collision_vehicle"])
    return Collision(time=float(traj["collision_time"]), vehicle=n, headway=float(traj["min_headway"][n - 1]))


def entity_label(label: str) -> str:
    """A run label as one entity-path part that needs no escaping: every run of characters other than
    ASCII letters, digits, '.', '-', '_' becomes one '_' ("alpha=2.00,k=0.830 (safe)" ->
    "alpha_2.00_k_0.830_safe"); leading/trailing '_' go (a leading "__" is reserved by Rerun)."""
    part = re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("_")
    return "run" if part.strip(".") == "" else part


def run_entity(label: str, quantity: str) -> str:
    """The entity path of one quantity of one run, e.g. "runs/alpha_2.00_k_0.830_safe/velocity"."""
    return f"runs/{entity_label(label)}/{quantity}"


def _json_default(obj):
    """JSON for the numpy scalars, arrays and paths a config may hold."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"config value of type {type(obj).__name__} is not JSON serialisable")


def _time_column(t: np.ndarray):
    """The "time" index column for `send_columns`, in integer nanoseconds."""
    import rerun as rr

    # rerun's own float path truncates t * 1e9 (0.29 s -> 289999999 ns); round to the nearest ns instead.
    return rr.TimeColumn(TIMELINE, duration=np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype("timedelta64[ns]"))


def _checked_runs(runs: list[Run]) -> list[tuple[Run, str, np.ndarray, int]]:
    """(run, entity label, t, N) per run, after checking shapes; labels must stay distinct once sanitised."""
    if not runs:
        raise ValueError("write_recording needs at least one run")
    out, seen = [], {}
    for run in runs:
        part = entity_label(run.label)
        if part in seen:
            raise ValueError(f"run labels {seen[part]!r} and {run.label!r} both map to entity runs/{part}")
        seen[part] = run.label
        t = np.asarray(run.traj["t"], dtype=np.float64)
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"run {run.label!r}: t must be a non-empty 1-D array, got shape {t.shape}")
        if np.any(np.diff(t) < 0):
            raise ValueError(f"run {run.label!r}: t must be non-decreasing")
        n = np.shape(run.traj["v"])[1]
        for _, key, _ in QUANTITIES:
            if np.shape(run.traj[key]) != (t.size, n):
                raise ValueError(f"run {run.label!r}: {key} has shape {np.shape(run.traj[key])}, expected "
                                 f"{(t.size, n)}")
        for key in ("v_lead", "x_lead"):
            if np.shape(run.traj[key]) != (t.size,):
                raise ValueError(f"run {run.label!r}: {key} has shape {np.shape(run.traj[key])}, expected "
                                 f"{(t.size,)}")
        if not (run.a_max > 0 and run.D >= 0):
            raise ValueError(f"run {run.label!r}: a_max = {run.a_max}, D = {run.D}: need a_max > 0, D >= 0")
        if not (np.isfinite(run.ring_length) and run.ring_length >= 0):
            raise ValueError(f"run {run.label!r}: ring_length = {run.ring_length}: need a finite length >= 0")
        if run.band is not None and any(np.shape(run.band[q]) != (t.size, n) for q in ("q05", "q95")):
            raise ValueError(f"run {run.label!r}: its band's quantiles must have shape {(t.size, n)}")
        c = run.collision
        if c is not None and not (1 <= c.vehicle <= n and t[0] <= c.time <= t[-1]):
            raise ValueError(f"run {run.label!r}: collision {c} outside vehicles 1..{n} or times "
                             f"{t[0]:g}..{t[-1]:g} s")
        out.append((run, part, t, n))
    return out


# --- colours and road geometry (pure functions) ----------------------------------------------------------

def acceleration_colors(a: np.ndarray, a_max: float) -> np.ndarray:
    """RGB (uint8, shape a.shape + (3,)) on the diverging scale: -a_max red, 0 near-white, +a_max blue,
    linear in between, saturating beyond +-a_max."""
    u = np.clip(np.asarray(a, dtype=np.float64) / a_max, -1.0, 1.0)[..., None]
    zero, brake, accel = (np.array(c, dtype=np.float64) for c in (ZERO_RGB, BRAKE_RGB, ACCEL_RGB))
    rgb = np.where(u < 0, zero + (-u) * (brake - zero), zero + u * (accel - zero))
    return np.rint(rgb).astype(np.uint8)


def relative_positions(traj: dict) -> np.ndarray:
    """Front positions relative to the leader's front, x_n - x_l (T, N), <= 0 while nobody overtakes."""
    return np.asarray(traj["x"], dtype=np.float64) - np.asarray(traj["x_lead"], dtype=np.float64)[:, None]


def _box_length(D: float) -> float:
    """The length a vehicle box is drawn with: D, but at least 0.5 m (point vehicles would draw nothing)."""
    return max(D, 0.5)


def road_geometry(traj: dict, D: float) -> dict:
    """The road view's extent, from the whole run so that the platoon stays on screen: x from the rearmost
    box to the leader's front (padded), the boxes' height w (scaled with the extent so a long platoon's
    boxes stay visible), and the view's y range (+y is down in Rerun's 2D view)."""
    length = _box_length(D)
    x_lo = float(min(relative_positions(traj).min(), 0.0)) - length
    x_hi = float(max(relative_positions(traj).max(), 0.0))
    span = max(x_hi - x_lo, 1.0)
    w = float(np.clip(span / 100, 1.5, 8.0))
    pad = 0.03 * span
    return dict(x_range=(x_lo - pad, x_hi + pad), y_range=(-2.0 * w, 4.0 * w), w=w, x_lo=x_lo, x_hi=x_hi)


def speed_colors(v: np.ndarray, v_top: float) -> np.ndarray:
    """RGB (uint8, shape v.shape + (3,)) on the ring view's sequential scale: viridis (VIRIDIS_RGB) from 0 m/s
    (dark purple) to v_top (yellow), linear in between, clipped to [0, v_top]."""
    u = np.clip(np.asarray(v, dtype=np.float64) / (v_top if v_top > 0 else 1.0), 0.0, 1.0)
    anchors = np.array(VIRIDIS_RGB, dtype=np.float64)
    pos = u * (len(anchors) - 1)
    i = np.minimum(pos.astype(np.int64), len(anchors) - 2)
    f = (pos - i)[..., None]
    return np.rint(anchors[i] * (1 - f) + anchors[i + 1] * f).astype(np.uint8)


def top_speed(traj: dict) -> float:
    """The top of a ring run's speed scale: its largest speed (1 m/s where every vehicle stands still)."""
    v_top = float(np.max(traj["v"])) if np.size(traj["v"]) else 0.0
    return v_top if v_top > 0 else 1.0


def ring_radius(length: float) -> float:
    """The radius of a ring of circumference `length`: L / 2 pi."""
    return length / (2 * np.pi)


def ring_xy(s: np.ndarray, length: float) -> np.ndarray:
    """The point (shape s.shape + (2,)) at arc position s [m] on the circle of circumference `length` centred
    at the origin: angle theta = 2 pi s / L from the +x axis, (R cos theta, -R sin theta). Rerun's 2D view draws
    +y downwards, so theta, and the traffic, turn anticlockwise on screen."""
    theta = 2 * np.pi * np.asarray(s, dtype=np.float64) / length
    r = ring_radius(length)
    return np.stack([r * np.cos(theta), -r * np.sin(theta)], axis=-1)


def ring_width(length: float) -> float:
    """The ring view's road (and vehicle box) width: scaled with the ring, L / 100, within 1.5 ... 8 m."""
    return float(np.clip(length / 100, 1.5, 8.0))


def ring_extent(length: float) -> float:
    """Half the side of the square the ring view frames, centred on the ring: its radius and two road widths."""
    return ring_radius(length) + 2 * ring_width(length)


def ring_arcs(traj: dict, length: float, D: float) -> tuple[np.ndarray, float]:
    """The vehicles' boxes in the ring view: (T, N, ARC_POINTS, 2) points along the circle, vehicle n's arc from
    its rear to its front, and the line radius r that draws them. The box spans [x_n - l, x_n] (l =
    `_box_length(D)`, the road view's box); Rerun caps a line strip with half-discs of its radius, so the arc's
    ends lie r inside the box's. The arc's middle point, ARC_POINTS // 2, is the box's centre, at angle
    2 pi (x_n - l / 2) / L."""
    box = _box_length(D)
    r = min(ring_width(length), box) / 2
    s = np.asarray(traj["x"], dtype=np.float64)[..., None] - box + r + np.linspace(0.0, box - 2 * r, ARC_POINTS)
    return ring_xy(s, length), r


def saturation_events(traj: dict, a_max: float) -> list[tuple[float, int, float]]:
    """(time, vehicle (1-based), a) each time a vehicle's |a| reaches a_max from below (Eq. 2.3's clip
    taking over), on the recorded samples, in time order."""
    a = np.asarray(traj["a"], dtype=np.float64)
    at_limit = np.abs(a) >= a_max * SATURATED
    entering = at_limit & ~np.vstack([np.zeros((1, a.shape[1]), bool), at_limit[:-1]])
    rows, cols = np.nonzero(entering)
    order = np.lexsort((cols, rows))
    t = np.asarray(traj["t"], dtype=np.float64)
    return [(float(t[r]), int(c) + 1, float(a[r, c])) for r, c in zip(rows[order], cols[order])]


def _fmt(value) -> str:
    """A parameter value for the text panel: numbers in %g, anything else as is."""
    return f"{value:g}" if isinstance(value, (int, float, np.number)) and not isinstance(value, bool) else str(value)


def collision_text(c: Collision | None) -> str:
    """One line about a run's first collision."""
    if c is None:
        return "no collision"
    return f"first collision: vehicle {c.vehicle} at t = {c.time:.2f} s, headway {c.headway:.3g} m"


def about_markdown(run: Run, n: int) -> str:
    """The run's text panel: its parameters, its first collision, and how to read the road (or ring) view."""
    rows = "\n".join(f"| {k} | {_fmt(v)} |" for k, v in run.params.items())
    head = f"### {run.label}\n\n| parameter | value |\n|---|---|\n{rows}\n\n**{collision_text(run.collision)}**\n\n"
    if run.ring_length > 0:
        L = run.ring_length
        return (head + f"Ring view: {n} vehicles on a ring of circumference L = {L:g} m (radius {ring_radius(L):.3g} "
                f"m); vehicle 1 follows vehicle {n}, nobody leads. They drive anticlockwise; the tick on the right is "
                f"x = 0, a vehicle at x is at angle 2πx/L. Each box is one vehicle, D = {run.D:g} m long, labelled "
                f"by its number and coloured by its speed: viridis, dark purple 0 m/s to yellow "
                f"{top_speed(run.traj):.3g} m/s (the run's top speed; key inside the ring). Magenta: the first "
                f"collision. Plots show the whole run; the gray line in the headway plot is H = 0 (vehicle 1's "
                f"headway is to vehicle {n}).")
    return (head + f"Road view: {n} followers behind the leader (amber, front at 0), positions relative to the "
            f"leader's front; each box is one vehicle, D = {run.D:g} m long, labelled by its number and coloured "
            f"by its acceleration: red −a_max, white 0, blue +a_max (a_max = {run.a_max:g} m/s², the scale "
            f"saturates there). Magenta: the first collision. Plots show the whole run; the gray line in the "
            f"headway plot is H = 0.")


def _map_arrays(map_points: dict) -> tuple[np.ndarray, np.ndarray, str, str, list]:
    """(xy (P, 2), class id per point, x label, y label, [(class name, rgb)]) of a map, checked."""
    x = np.asarray(map_points["x"], dtype=np.float64).ravel()
    y = np.asarray(map_points["y"], dtype=np.float64).ravel()
    verdict = np.asarray(map_points["verdict"]).ravel().astype(np.int64)
    if not x.size == y.size == verdict.size:
        raise ValueError(f"map_points: x, y, verdict differ in length ({x.size}, {y.size}, {verdict.size})")
    names = [str(c) for c in map_points.get("classes") or ("no collision", "collision")]
    if len(names) > len(CLASS_RGB):
        raise ValueError(f"map_points: at most {len(CLASS_RGB)} classes, got {len(names)}")
    classes = list(zip(names, CLASS_RGB))
    if verdict.size and (verdict.min() < 0 or verdict.max() >= len(classes)):
        raise ValueError(f"map_points: verdict values must be class indices 0..{len(classes) - 1}")
    return (np.column_stack([x, y]), verdict, str(map_points.get("x_label", "x")), str(map_points.get("y_label", "y")),
            classes)


def _bounds(xy: np.ndarray):
    """2-D view bounds framing the points with a 5 % margin."""
    import rerun.blueprint as rrb

    lo, hi = (xy.min(axis=0), xy.max(axis=0)) if xy.size else (np.zeros(2), np.ones(2))
    pad = np.where(hi > lo, 0.05 * (hi - lo), 0.5)
    return rrb.VisualBounds2D(x_range=[lo[0] - pad[0], hi[0] + pad[0]], y_range=[lo[1] - pad[1], hi[1] + pad[1]])


def _run_tab(run: Run, part: str):
    """A run's tab: road view beside its parameters and events, then velocity, acceleration and headway plots,
    each over the whole run (the default would show ~60 s around the cursor). A ring run: the ring view (framed
    on the circle) over its parameters and events on the left, the three plots stacked on the right."""
    import rerun.blueprint as rrb

    base = f"/runs/{part}"
    ring = run.ring_length > 0
    whole = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    extra = {"velocity": [] if ring else [f"{base}/leader_velocity"], "acceleration": [f"{base}/saturation"],
             "headway": [f"{base}/headway_zero"]}
    if run.band is not None:
        extra["velocity"] += [f"{base}/velocity_q05", f"{base}/velocity_q95"]
    titles = {q: title for q, _, title in QUANTITIES}
    t = np.asarray(run.traj["t"], dtype=np.float64)
    # the data range (time_ranges) and the x axis (view_range) both span the run, start to end
    axis = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.absolute(seconds=float(t[0])),
                                                 end=rrb.TimeRangeBoundary.absolute(seconds=float(t[-1]))))
    plots = [rrb.TimeSeriesView(origin=base, contents=[f"{base}/{q}"] + extra[q], name=titles[q], time_ranges=whole,
                                axis_x=axis) for q in PLOTTED]
    if ring:
        edge = ring_extent(run.ring_length)
        road = rrb.Spatial2DView(origin=f"{base}/ring", name=f"ring: circumference {run.ring_length:g} m, "
                                 "driving anticlockwise, colour = speed",
                                 visual_bounds=rrb.VisualBounds2D(x_range=[-edge, edge], y_range=[-edge, edge]))
    else:
        g = road_geometry(run.traj, run.D)
        road = rrb.Spatial2DView(origin=f"{base}/road", name="road: position relative to the leader [m]",
                                 visual_bounds=rrb.VisualBounds2D(x_range=list(g["x_range"]),
                                                                  y_range=list(g["y_range"])))
    about = rrb.TextDocumentView(origin=f"{base}/about", name="parameters")
    events = rrb.TextLogView(origin=f"{base}/events", name="events")
    if ring:  # the ring is round: it gets a tall column of its own, the plots stacked beside it
        return rrb.Horizontal(rrb.Vertical(road, rrb.Horizontal(about, events), row_shares=[3, 1]),
                              rrb.Vertical(*plots), column_shares=[2, 3], name=run.label)
    side = rrb.Vertical(about, events, row_shares=[3, 2])
    return rrb.Vertical(rrb.Horizontal(road, side, column_shares=[3, 1]), *plots, row_shares=[3, 2, 2, 2],
                        name=run.label)


def blueprint(runs: list[Run], map_points: dict | None = None):
    """The default layout: a tab per run (`_run_tab`); the map (when given) on the left, framed on its
    points, with its key below. Rerun's 2D view draws +y downwards (image convention, not configurable in
    0.41), so the map view's title says which way each axis runs. The blueprint and selection panels start
    collapsed (the views get the room; hovering still shows a point's values), the time panel as a bar."""
    import rerun.blueprint as rrb

    tabs = rrb.Tabs(*[_run_tab(run, entity_label(run.label)) for run in runs], name="runs")
    if map_points is not None:
        xy, _, x_label, y_label, classes = _map_arrays(map_points)
        view = rrb.Spatial2DView(origin="/map", name=f"map: {x_label} →, {y_label} ↓", visual_bounds=_bounds(xy))
        key = rrb.Spatial2DView(origin="/map_key", name="map key", visual_bounds=rrb.VisualBounds2D(
            x_range=[-0.5, 8.0], y_range=[-0.7, len(classes) - 0.3]))
        layout = rrb.Horizontal(rrb.Vertical(view, key, row_shares=[5, 1]), tabs, column_shares=[1, 2])
    else:
        layout = tabs
    return rrb.Blueprint(layout, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed"))


def _send_series(rec, entity: str, t: np.ndarray, values: np.ndarray, names: list[str], style=None) -> None:
    """One entity of scalar series: its names (and style) static, all rows in one send_columns call."""
    import rerun as rr

    rec.log(entity, style or rr.SeriesLines(names=names), static=True, strict=True)
    rec.send_columns(entity, indexes=[_time_column(t)], strict=True,
                     columns=rr.Scalars.columns(scalars=np.ascontiguousarray(values, dtype=np.float64)))


def _send_road(rec, base: str, run: Run, t: np.ndarray, n: int) -> None:
    """The road view of one run: the followers' boxes (moving, coloured by acceleration), the leader's box,
    the lane edges, a colour key, and the collision marker from the collision on."""
    import rerun as rr

    g, length, w = road_geometry(run.traj, run.D), _box_length(run.D), road_geometry(run.traj, run.D)["w"]
    front = relative_positions(run.traj)
    centers = np.stack([front - length / 2, np.zeros_like(front)], axis=-1).reshape(-1, 2).astype(np.float32)
    colors = acceleration_colors(run.traj["a"], run.a_max).reshape(-1, 3)
    entity = f"{base}/road/vehicles"
    # Boxes2D draws outlines only: an outline of half-width r around a box shrunk by r fills it (no hole
    # is left across the box's shorter side, since its half-size - r < r).
    r = 0.3 * min(length, w)
    rec.log(entity, rr.Boxes2D.from_fields(half_sizes=np.tile([length / 2 - r, w / 2 - r], (n, 1)), radii=[r] * n,
                                           labels=[str(i) for i in range(1, n + 1)], show_labels=True,
                                           draw_order=20.0), static=True, strict=True)
    rec.send_columns(entity, indexes=[_time_column(t)], strict=True,
                     columns=rr.Boxes2D.columns(centers=centers, colors=colors).partition([n] * t.size))
    rec.log(f"{base}/road/leader", rr.Boxes2D(centers=[[-length / 2, 0.0]], half_sizes=[[length / 2 - r, w / 2 - r]],
                                              radii=[r], colors=[LEADER_RGB], labels=["leader"], show_labels=True,
                                              draw_order=20.0), static=True, strict=True)
    x_lo, x_hi = g["x_range"]
    edges = [[[x_lo, -w], [x_hi, -w]], [[x_lo, w], [x_hi, w]]]
    rec.log(f"{base}/road/lane", rr.LineStrips2D(edges, colors=[(90, 90, 90)], draw_order=5.0), static=True,
            strict=True)
    # colour key under the road: -a_max ... +a_max in nine steps
    steps = np.linspace(-run.a_max, run.a_max, 9)
    kx = x_lo + (np.arange(steps.size) + 0.5) * (x_hi - x_lo) / 3 / steps.size
    labels = [f"{v:+g} m/s²" if i in (0, steps.size - 1) else "a = 0" if i == steps.size // 2 else ""
              for i, v in enumerate(steps)]
    kw = (x_hi - x_lo) / 3 / steps.size
    kr = 0.3 * min(kw, w)
    rec.log(f"{base}/road/key", rr.Boxes2D(centers=np.column_stack([kx, np.full(steps.size, 3 * w)]),
                                           half_sizes=[[kw / 2 - kr, w / 2 - kr]] * steps.size, radii=[kr] * steps.size,
                                           colors=acceleration_colors(steps, run.a_max), labels=labels,
                                           show_labels=True), static=True, strict=True)
    c = run.collision
    if c is not None:
        r = min(int(np.searchsorted(t, c.time - 1e-9)), t.size - 1)  # the first sample at or after it
        rec.send_columns(f"{base}/road/collision", indexes=[_time_column([c.time])], strict=True,
                         columns=rr.Points2D.columns(
                             positions=[[front[r, c.vehicle - 1], 0.0]], colors=[MARKER_RGB],
                             radii=[rr.Radius.ui_points(9.0)], labels=[f"collision: vehicle {c.vehicle}"],
                             show_labels=[True], draw_order=[30.0]))


def _send_ring(rec, base: str, run: Run, t: np.ndarray, n: int) -> None:
    """The ring view of one run: the circuit, the x = 0 tick, the vehicles' boxes (arcs moving around the ring,
    coloured by speed) in one send_columns call, the speed key, and the collision marker from the collision on."""
    import rerun as rr

    L, w = run.ring_length, ring_width(run.ring_length)
    R = ring_radius(L)
    circle = ring_xy(np.linspace(0.0, L, CIRCLE_POINTS), L)
    rec.log(f"{base}/ring/circuit", rr.LineStrips2D([circle], colors=[RING_RGB], radii=[0.3 * w], draw_order=5.0),
            static=True, strict=True)
    rec.log(f"{base}/ring/start", rr.LineStrips2D([[[R + 0.7 * w, 0.0], [R + 1.5 * w, 0.0]]], colors=[TEXT_RGB],
                                                  radii=[0.15 * w], labels=["x = 0"], show_labels=True,
                                                  draw_order=6.0), static=True, strict=True)
    arcs, r = ring_arcs(run.traj, L, run.D)
    entity = f"{base}/ring/vehicles"
    rec.log(entity, rr.LineStrips2D.from_fields(radii=[r] * n, labels=[str(i) for i in range(1, n + 1)],
                                                show_labels=True, draw_order=20.0), static=True, strict=True)
    v_top = top_speed(run.traj)
    rec.send_columns(entity, indexes=[_time_column(t)], strict=True, columns=rr.LineStrips2D.columns(
        strips=arcs.reshape(-1, ARC_POINTS, 2).astype(np.float32),
        colors=speed_colors(run.traj["v"], v_top).reshape(-1, 3)).partition([n] * t.size))
    # speed key across the middle of the ring: 0 ... v_top in nine steps
    steps = np.linspace(0.0, v_top, 9)
    kw = 1.2 * R / steps.size
    kr = 0.3 * min(kw, w)
    kx = -0.6 * R + (np.arange(steps.size) + 0.5) * kw
    rec.log(f"{base}/ring/key", rr.Boxes2D(centers=np.column_stack([kx, np.zeros(steps.size)]),
                                           half_sizes=[[kw / 2 - kr, w / 2 - kr]] * steps.size, radii=[kr] * steps.size,
                                           colors=speed_colors(steps, v_top)), static=True, strict=True)
    # the key's words in a light gray of their own (a label takes its instance's colour: dark purple is unreadable)
    rec.log(f"{base}/ring/key_text", rr.Points2D([[kx[0], -1.5 * w], [kx[-1], -1.5 * w], [0.0, 1.5 * w]],
                                                 colors=[TEXT_RGB], radii=[rr.Radius.ui_points(0.5)], labels=[
                                                     "0 m/s", f"{v_top:.3g} m/s", "speed"], show_labels=True),
            static=True, strict=True)
    c = run.collision
    if c is not None:
        i = min(int(np.searchsorted(t, c.time - 1e-9)), t.size - 1)  # the first sample at or after it
        rec.send_columns(f"{base}/ring/collision", indexes=[_time_column([c.time])], strict=True,
                         columns=rr.Points2D.columns(
                             positions=[ring_xy(run.traj["x"][i, c.vehicle - 1], L)], colors=[MARKER_RGB],
                             radii=[rr.Radius.ui_points(9.0)], labels=[f"collision: vehicle {c.vehicle}"],
                             show_labels=[True], draw_order=[30.0]))


def _send_events(rec, base: str, run: Run, t: np.ndarray) -> None:
    """The text log (collision, saturation moments) and the saturation points on the acceleration plot."""
    import rerun as rr

    events = []  # (time, level, text)
    if run.collision is not None:
        events.append((run.collision.time, "WARN", collision_text(run.collision)))
    sat = saturation_events(run.traj, run.a_max) if run.saturation else []
    for time, vehicle, a in sat:
        side = "-a_max (braking limit)" if a < 0 else "+a_max (acceleration limit)"
        events.append((time, "INFO", f"vehicle {vehicle} reaches {side} at t = {time:.2f} s"))
    if events:
        events.sort(key=lambda e: e[0])
        rec.send_columns(f"{base}/events", indexes=[_time_column([e[0] for e in events])], strict=True,
                         columns=rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events]))
    if sat:
        style = rr.SeriesPoints(names=["|a| reaches a_max"], colors=[MARKER_RGB], markers=["cross"],
                                marker_sizes=[6.0])
        _send_series(rec, f"{base}/saturation", np.array([s[0] for s in sat]), np.array([s[2] for s in sat]),
                     [], style)


def _send_map(rec, map_points: dict) -> None:
    """The map's points (colour and class by verdict; hover label and per-point values give the parameters
    and verdict) and its key (one labelled point per class)."""
    import rerun as rr

    xy, verdict, x_label, y_label, classes = _map_arrays(map_points)
    names = [classes[v][0] for v in verdict]
    hover = [f"{x_label}={px:.6g}, {y_label}={py:.6g}: {name}" for (px, py), name in zip(xy, names)]
    rgb = np.array([c[1] for c in classes], dtype=np.uint8)
    rec.log("map", rr.AnnotationContext([(i, name, c) for i, (name, c) in enumerate(classes)]), static=True,
            strict=True)
    rec.log("map", rr.Points2D(xy, colors=rgb[verdict] if verdict.size else None, class_ids=verdict, labels=hover,
                               show_labels=False, radii=rr.Radius.ui_points(4.0)), static=True, strict=True)
    rec.log("map", rr.AnyValues(x_label=x_label, y_label=y_label), static=True, strict=True)
    rec.log("map", rr.AnyValues(**{x_label: xy[:, 0], y_label: xy[:, 1], "verdict": names}), static=True, strict=True)
    rec.log("map_key", rr.Points2D([[4.0, float(i)] for i in range(len(classes))], colors=rgb, labels=[
        name for name, _ in classes], show_labels=True, radii=rr.Radius.ui_points(6.0)), static=True, strict=True)


def _run_property(run: Run, part: str) -> dict:
    """What the recording property says about one run."""
    c = run.collision
    return {"label": run.label, "entity": f"runs/{part}", "params": run.params, "end_time": float(run.traj["t"][-1]),
            "collision": None if c is None else {"time": c.time, "vehicle": c.vehicle, "headway": c.headway}}


def _write(tmp: Path, checked, *, name: str, config_json: str, config_hash: str, map_points: dict | None) -> None:
    """Stream everything into the .rrd at `tmp` (a file sink, closed at the end)."""
    import rerun as rr
    from rerun.error_utils import RerunWarning

    rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=config_hash or None)
    if not rec.is_enabled():
        raise RuntimeError("Rerun logging is disabled (RERUN=off?): no recording can be written")
    with warnings.catch_warnings():
        # rerun reports bad data as a RerunWarning and logs nothing; here that must fail the write
        warnings.simplefilter("error", category=RerunWarning)
        rec.save(tmp, default_blueprint=blueprint([run for run, *_ in checked], map_points))
        try:
            rec.send_recording_name(name)
            rec.send_property(PROPERTY, rr.AnyValues(
                name=name,
                config=config_json,
                config_hash=config_hash,
                runs=json.dumps([_run_property(run, part) for run, part, *_ in checked], default=_json_default),
            ))
            for run, part, t, n in checked:
                base = f"runs/{part}"
                names = [f"vehicle {i}" for i in range(1, n + 1)]
                for quantity, key, _ in QUANTITIES:
                    _send_series(rec, f"{base}/{quantity}", t, run.traj[key], names)
                if run.band is not None:  # the members' 5-95 % range of each vehicle's speed
                    for q in ("q05", "q95"):
                        _send_series(rec, f"{base}/velocity_{q}", t, run.band[q],
                                     [f"vehicle {i} {q[1:]} % of {run.band['members']} members" for i in
                                      range(1, n + 1)], rr.SeriesLines(widths=[0.5] * n))
                if run.ring_length == 0:  # a ring has no leader: vehicle 1's speed is in velocity already
                    _send_series(rec, f"{base}/leader_velocity", t, run.traj["v_lead"], ["leader"])
                _send_series(rec, f"{base}/headway_zero", t[[0, -1]], np.zeros(2), [], rr.SeriesLines(
                    names=["H = 0"], colors=[(160, 160, 160)], widths=[1.0]))
                if run.ring_length > 0:
                    _send_ring(rec, base, run, t, n)
                else:
                    _send_road(rec, base, run, t, n)
                _send_events(rec, base, run, t)
                rec.log(f"{base}/about", rr.TextDocument(about_markdown(run, n), media_type=rr.MediaType.MARKDOWN),
                        static=True, strict=True)
            if map_points is not None:
                _send_map(rec, map_points)
        finally:
            rec.flush()
            rec.disconnect()  # closes the file sink: footer written, file complete


def write_recording(path: Path, runs: list[Run], *, name: str, config: dict, config_hash: str,
                    map_points: dict | None = None) -> Path:
    """Write the runs (and optionally a map) to the .rrd at `path`, atomically; return `path`.

    map_points: {"x", "y": arrays, "verdict": a class index per point (bool: True = collision),
    "x_label", "y_label": axis names, optional "classes": the class names indexed by verdict, coloured
    CLASS_RGB in order (default ["no collision" (gray), "collision" (red)])}.
    """
    path = Path(path)
    checked = _checked_runs(runs)
    if map_points is not None:
        _map_arrays(map_points)  # fail before any file exists
    config_json = json.dumps(config, sort_keys=True, default=_json_default)
    # The file's uncompressed size: per run and sample, 4 quantities x n vehicles + the leader as float64, and
    # per entity a time (8 bytes) and a row id (16 bytes); the map's points with their hover labels; headroom.
    # A ring run's boxes are arcs: ARC_POINTS float32 points per vehicle and sample.
    nbytes = sum(t.size * ((4 * n + 1) * 8 + 5 * 24 + (n * ARC_POINTS * 8 if run.ring_length > 0 else 0)
                          + (2 * (n * 8 + 24) if run.band is not None else 0))
                 for run, _, t, n in checked) + len(config_json) + (1 << 16)
    if map_points is not None:
        nbytes += 128 * np.size(map_points["x"])

    return write_rrd(path, nbytes, lambda tmp: _write(tmp, checked, name=name, config_json=config_json,
                                                      config_hash=config_hash, map_points=map_points))


def write_rrd(path: Path, nbytes: int, write) -> Path:
    """A recording written by write(tmp) into a temp file of at least `nbytes` reserved, checked, renamed to
    `path`. Rerun's file writer hangs in flush when the disk fills while it drains, and otherwise reports only
    "File-writer thread shut down prematurely": the space is reserved first, and the OS asked why on a failure.
    Before the rename the file must hold a recording and its footer (the chunk manifest, written when the sink
    closes), which `RrdReader.store()` needs: that catches a sink that failed silently or is still open."""
    from rerun.chunk import RrdReader

    from .errors import probe_write, reserve

    def checked_write(tmp: Path) -> None:
        """Write into the temp file `tmp`, then check it reads back."""
        reserve(tmp, nbytes)
        try:
            write(tmp)
        except RuntimeError:
            probe_write(tmp)  # raises the OSError (ENOSPC, EFBIG, EDQUOT) behind the failure, if it was one
            raise
        reader = RrdReader(tmp)
        if not reader.recordings() or len(reader.store()) == 0:
            raise RuntimeError(f"rerun wrote no complete recording to {tmp}")

    atomic_write_bytes(path, checked_write)
    return path


def _entity(entity: str) -> str:
    """An entity path in the store's spelling: one leading '/'."""
    return "/" + entity.strip("/")


def read_series(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """The scalar series logged at `entity` (e.g. "runs/<label>/velocity"): t (T,) in seconds and values
    (T, N), one column per series (N = 1 for leader_velocity), sorted by time."""
    from rerun.chunk import RrdReader

    entity = _entity(entity)
    ts, vs = [], []
    chunks = RrdReader(path).store().stream().filter(content=entity, is_static=False, components=SCALARS)
    for chunk in chunks:
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        times = batch.column(batch.schema.get_field_index(TIMELINE))
        column = batch.column(batch.schema.get_field_index(SCALARS))
        lengths = column.value_lengths().to_numpy(zero_copy_only=False)
        if column.null_count or lengths.size and np.any(lengths != lengths[0]):
            raise ValueError(f"{entity}: rows with differing numbers of scalars")
        n = int(lengths[0]) if lengths.size else 0
        ts.append(times.to_numpy(zero_copy_only=False).astype("timedelta64[ns]").astype(np.int64))
        vs.append(column.flatten().to_numpy(zero_copy_only=False).reshape(len(batch), n))
    if not ts:
        raise KeyError(f"no scalar series at {entity} in {path}")
    if len({v.shape[1] for v in vs}) != 1:
        raise ValueError(f"{entity}: chunks with differing numbers of series")
    t_ns, values = np.concatenate(ts), np.concatenate(vs)
    order = np.argsort(t_ns, kind="stable")
    return t_ns[order] / 1e9, values[order]


def _scalar(column) -> object:
    """The first value of a property column, unwrapped from a one-element list."""
    value = column.to_pylist()[0]
    return value[0] if isinstance(value, list) and len(value) == 1 else value


def read_properties(path: Path) -> dict:
    """What `write_recording` stored about the recording: name, config (dict), config_hash, runs
    ([{"label", "entity"}]), plus application_id and recording_id from the store itself."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    entries = reader.recordings()
    if not entries:
        raise ValueError(f"{path}: no recording in the file")
    out = {"application_id": entries[0].application_id, "recording_id": entries[0].recording_id}
    raw: dict = {}
    for chunk in reader.store().stream().filter(content=f"/__properties/{PROPERTY}", is_static=True):
        batch = chunk.to_record_batch()
        for field, column in zip(batch.schema, batch.columns):
            if (field.metadata or {}).get(b"rerun:kind") == b"data":
                raw[field.name] = _scalar(column)
    if not raw:
        raise KeyError(f"{path}: no {PROPERTY!r} recording property")
    out.update(raw)
    for key in ("config", "runs"):
        if key in out:
            out[key] = json.loads(out[key])
    return out
