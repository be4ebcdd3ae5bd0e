"""The real Rerun viewer (rerun-sdk 0.41's native binary), run without a window, to screenshot recordings.

The viewer starts headless on a free loopback port (`--bind 127.0.0.1`: never on every interface) and renders
through Mesa's software Vulkan driver where there is no GPU (Debian packages mesa-vulkan-drivers, libvulkan1;
`WGPU_BACKEND=vulkan`). It is driven with `rerun.experimental.ViewerClient`: open a recording, wait until it is
loaded, set the time cursor, then take screenshots until two in a row are identical (chunks load lazily and
start-up notifications fade for a few seconds). It is stopped by its PID, never by name.

`unavailable()` says why no viewer can run here (or None); callers skip or degrade on it.

`ring_view_screenshot()` re-makes docs/ring-view.png, the ring view of a stop-and-go wave (RING_WAVE).
"""

from __future__ import annotations

import ctypes.util
import os
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from .store import atomic_write_bytes

WINDOW = (1600, 1000)
SETTLE_S = 5.0  # from start-up: notifications cover part of the window for a few seconds
STABLE_GAP_S = 1.0  # two screenshots this far apart must be identical
TIMEOUT_S = 60.0  # for start-up, loading, and settling each
VULKAN_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d")


class ViewerError(RuntimeError):
    """The viewer could not start, load or settle; the message says which and why."""


def binary() -> Path | None:
    """The viewer binary inside the installed rerun_cli package (the bin/rerun Python wrapper would leave
    the binary running when stopped), or None."""
    try:
        import rerun_cli
    except ImportError:
        return None
    path = Path(rerun_cli.__file__).parent / "rerun"
    return path if path.is_file() and os.access(path, os.X_OK) else None


def unavailable() -> str | None:
    """Why the headless viewer cannot run on this machine, or None when it can."""
    if binary() is None:
        return "the rerun viewer binary (rerun_cli/rerun from rerun-sdk) is not installed"
    icds = [p for d in VULKAN_ICD_DIRS if Path(d).is_dir() for p in Path(d).glob("*.json")]
    if not icds:
        return ("no Vulkan driver: install mesa-vulkan-drivers and libvulkan1 "
                "(apt-get install -y --no-install-recommends mesa-vulkan-drivers libvulkan1)")
    if ctypes.util.find_library("vulkan") is None:
        return "no Vulkan loader: install libvulkan1"
    return None


def free_port() -> int:
    """A loopback TCP port nobody listens on now (the OS picks it; checked by connecting)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with socket.socket() as s:
        s.settimeout(0.2)
        if s.connect_ex(("127.0.0.1", port)) == 0:  # a leftover viewer would answer here
            raise ViewerError(f"port {port} is already in use")
    return port


@dataclass
class Capture:
    """A screenshot of the whole viewer, and of each visible view (keyed by its entity origin)."""

    png: bytes
    views: list  # (origin, e.g. "/runs/<label>/road", view class, name, PNG bytes) per view on the tab shown
    time: float | None  # the time cursor [s], None = as the viewer chose
    seconds: float  # how long the capture took, from open


class Viewer:
    """One headless viewer process: `with Viewer() as v: v.capture(path, time=...)`."""

    def __init__(self, window: tuple[int, int] = WINDOW, log: Path | None = None):
        """Remember the settings; nothing starts before `start()` (or `with`)."""
        self.window, self.log = window, log
        self.process: subprocess.Popen | None = None
        self.client = None
        self.started = 0.0

    def start(self) -> "Viewer":
        """Start the viewer on a free loopback port and wait until it answers."""
        reason = unavailable()
        if reason:
            raise ViewerError(reason)
        from rerun.experimental import ViewerClient

        port = free_port()
        env = dict(os.environ, WGPU_BACKEND=os.environ.get("WGPU_BACKEND", "vulkan"))
        args = [str(binary()), "--headless", "--bind", "127.0.0.1", "--port", str(port),
                "--window-size", f"{self.window[0]}x{self.window[1]}", "--hide-welcome-screen"]
        err = open(self.log, "ab") if self.log else subprocess.DEVNULL
        try:
            self.process = subprocess.Popen(args, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                            stderr=err)
        finally:
            if self.log:
                err.close()
        self.started = time.monotonic()
        deadline = self.started + TIMEOUT_S
        last = None
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise ViewerError(f"the viewer exited at start-up with code {self.process.returncode}")
            try:
                self.client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                self.client.get_state()
                return self
            except Exception as e:  # noqa: BLE001 - not listening yet; any failure means "try again"
                last = e
                time.sleep(0.2)
        self.stop()
        raise ViewerError(f"the viewer did not answer on port {port} within {TIMEOUT_S:.0f} s ({last})")

    def stop(self) -> None:
        """Stop the viewer by its PID (terminate, then kill after 5 s)."""
        p, self.process, self.client = self.process, None, None
        if p is None or p.poll() is not None:
            return
        p.terminate()
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)

    def __enter__(self) -> "Viewer":
        """Start it."""
        return self.start()

    def __exit__(self, *exc) -> None:
        """Stop it, whatever happened."""
        self.stop()

    def _loaded(self, deadline: float):
        """Poll until nothing is loading and the open recording has its timelines; return the state."""
        while time.monotonic() < deadline:
            state = self.client.get_state()
            if not state.loading and state.recordings and all(r.timelines for r in state.recordings):
                return state
            time.sleep(0.2)
        raise ViewerError(f"the recording did not finish loading within {TIMEOUT_S:.0f} s")

    def _stable(self, deadline: float, view_id: str | None = None) -> bytes:
        """Screenshots STABLE_GAP_S apart until two are identical (lazy chunks and fading notifications
        change the picture until then)."""
        previous = None
        while time.monotonic() < deadline:
            png = self.client.take_screenshot(view_id)
            if png == previous:
                return png
            previous = png
            time.sleep(STABLE_GAP_S)
        raise ViewerError(f"the picture did not settle within {TIMEOUT_S:.0f} s")

    def capture(self, rrd: Path, time_s: float | None = None, views: bool = True) -> Capture:
        """Open `rrd` (closing whatever was open), set the time cursor (seconds on the "time" timeline,
        paused), wait until the picture is stable and return it, with one screenshot per visible view."""
        from .recording import TIMELINE

        rrd = Path(rrd).resolve()
        if not rrd.is_file():
            raise ViewerError(f"{rrd}: no such file")
        begin = time.monotonic()
        if self.client.get_state().recordings:
            self.client.close("all")
        self.client.open(str(rrd))
        self._loaded(begin + TIMEOUT_S)
        # The viewer keeps one active blueprint per application id: a second accplat recording would be shown
        # in the first one's layout. Use the recording's own default blueprint instead.
        self.client.run_command("recording.reset_blueprint_to_default")
        if time_s is not None:
            self.client.set_time(TIMELINE, duration=float(time_s), play_state="paused")
        else:
            self.client.set_time(TIMELINE, play_state="paused")
        time.sleep(max(0.0, self.started + SETTLE_S - time.monotonic()))
        png = self._stable(time.monotonic() + TIMEOUT_S)
        shots = []
        if views:
            for view in self.client.get_state().views:
                if view.visible:
                    try:
                        shot = self.client.take_screenshot(view.view_id)
                        shots.append((view.origin, view.view_class, view.name, shot))
                    except ConnectionError:  # "not found": a view on a tab not shown cannot be captured
                        continue
        return Capture(png, shots, time_s, time.monotonic() - begin)


def default_time(rrd: Path) -> float:
    """The moment a screenshot of a recording shows by default: just after the first run's first collision
    (its marker and the overlapping boxes on screen), else the end of the first run (the tab shown first)."""
    from .recording import read_properties

    runs = read_properties(rrd).get("runs") or []
    if not runs:
        return 0.0
    first = runs[0]
    c = first.get("collision")
    end = float(first.get("end_time", 0.0))
    return min(end, float(c["time"]) + 0.5) if c else end


def screenshot(rrd: Path, out: Path, time_s: float | None = None) -> Capture:
    """Render `rrd` at `time_s` (default: `default_time`) in a fresh headless viewer and write the PNG to
    `out` atomically."""
    time_s = default_time(rrd) if time_s is None else time_s
    with Viewer() as viewer:
        cap = viewer.capture(rrd, time_s, views=False)
    atomic_write_bytes(Path(out), lambda tmp: tmp.write_bytes(cap.png))
    return cap


# The ring view's example (docs/ring-view.png): ext07b's IDM drivers on Sugiyama's circuit (22 vehicles of D = 5 m
# on 230 m), whose uniform flow is unstable: vehicle 1 set back by 0.5 m grows into a collision-free stop-and-go
# wave by the end of the run. A ring has no [leader].
RING_WAVE = {"kind": "single", "road": {"kind": "ring", "length": 230.0},
             "model": {"law": "idm", "model": "simple", "vehicles": 22, "D": 5.0, "a_max": 3.0, "b_max": 9.0},
             "numerics": {"duration": 900.0, "dt": 0.01}, "perturbation": {"vehicle": 1, "dx": -0.5}}
RING_VIEW_PNG = Path("docs/ring-view.png")
RING_VIEW_TIME = 880.0  # late in the run: the jam has formed


def ring_view_screenshot(out: Path = RING_VIEW_PNG, time_s: float = RING_VIEW_TIME, rrd: Path | None = None,
                         raw: dict | None = None) -> Capture:
    """Record the ring run `raw` (default RING_WAVE) as `accplat run` would (experiments.recorded_runs, then
    recording.write_recording; the .rrd goes to `rrd`, default a temp folder that is removed), render it in a
    fresh headless viewer at `time_s` and write the PNG of the whole viewer to `out` (default
    docs/ring-view.png, relative to the working directory), atomically. Re-run from the repository root:
    `.venv/bin/python -c "from accplat import viewer; viewer.ring_view_screenshot()"`."""
    import tempfile

    from . import config, experiments, recording

    exp = config.resolve(raw or RING_WAVE, "ring-wave")
    runs, points = experiments.recorded_runs(exp, None)
    h = experiments.key(exp)
    with tempfile.TemporaryDirectory(prefix="accplat-ring-") as tmp:
        path = Path(rrd) if rrd is not None else Path(tmp) / f"{h}.rrd"
        recording.write_recording(path, runs, name=exp.name, config=exp.to_dict(), config_hash=h, map_points=points)
        with Viewer() as viewer:
            cap = viewer.capture(path, time_s)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, lambda tmp_png: tmp_png.write_bytes(cap.png))
    return cap
