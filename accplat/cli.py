"""accplat: reproduce and extend Davis, "Nonlinear dynamics of autonomous vehicles with limits on acceleration".

Thin Typer commands: parse, call, print. Heavy imports (numba kernels, matplotlib) happen inside the commands
that need them, so `accplat --help` starts fast. User mistakes exit with code 2 and one line on stderr.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from .config import ConfigError
from .errors import OutputError, describe

app = typer.Typer(
    help=__doc__.split("\n\n")[0] + "\n\nExperiments are TOML files (one per figure) shipped with the package, "
    "plus your own in ./experiments or $ACCPLAT_EXPERIMENTS; results are Parquet tables "
    "under results/<name>/<config-hash>.parquet, figures under results/figures/.",
    no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)

from .cli_data import app as data_app  # noqa: E402

app.add_typer(data_app, name="data")

STATE = {"results": Path(os.environ.get("ACCPLAT_RESULTS", "results")), "progress": "auto"}


class ProgressStyle(str, Enum):
    """How a sweep reports progress on stderr."""

    auto = "auto"  # a bar when stderr is a terminal, else nothing
    bar = "bar"
    lines = "lines"  # one plain line per report ("NAME: DONE/TOTAL runs"), for logs and for tests that wait on it
    none = "none"


def main() -> None:
    """The `accplat` console script (and `python -m accplat`): the app, then an immediate exit. Python's own
    teardown after a command that loaded numba's compiled code took about 0.3 s of a 1 s `accplat simulate`
    (measured: the command's work ended at 0.7 s, the process at 1.0 s; 0.75 s with this exit). By the time a
    command returns, everything it wrote is whole and closed (atomic renames; a recording's sink disconnected),
    its thread pools joined and its temporary folders removed (each in a `with`), and what it printed is flushed
    (typer.echo flushes each line; the flushes below are for anything else), so nothing is left for the
    interpreter's exit handlers to do; os._exit skips them. An uncaught exception
    is not caught here: it ends the process as usual, with its traceback. Tests call `app` itself."""
    try:
        app(prog_name="accplat")
        code = 0
    except SystemExit as e:  # click ends every command with one
        if e.code is None or isinstance(e.code, int):
            code = e.code or 0
        else:  # as the interpreter does with SystemExit("text"): the text on stderr, status 1
            print(e.code, file=sys.stderr)
            code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def fail(message: str, code: int = 2):
    """Print one error line and exit with `code` (2: a user mistake)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def user_errors(fn):
    """ConfigError -> one line and exit 2; a failed write or other OS error (path and reason) -> one line and
    exit 1; Ctrl-C -> one line and exit 130. No tracebacks for any of them."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        """Run the command, turning user errors and Ctrl-C into one line."""
        try:
            return fn(*args, **kwargs)
        except ConfigError as e:
            fail(str(e))
        except OutputError as e:
            fail(str(e), 1)
        except OSError as e:
            fail(describe(e), 1)
        except KeyboardInterrupt:
            fail("interrupted; nothing was written under a final name", 130)

    return wrapper


def _version(value: bool) -> None:
    """--version: the package version and the code version (the hash of the numeric modules that keys every table)."""
    if value:
        from . import __version__, store

        typer.echo(f"accplat {__version__} (code version {store.code_version()})")
        raise typer.Exit()


@app.callback()
def options(results_dir: Annotated[Path, typer.Option(
        "--results-dir", help="Where tables, figures and recordings go (env ACCPLAT_RESULTS).")] = STATE["results"],
         version: Annotated[bool, typer.Option(
             "--version", callback=_version, is_eager=True,
             help="Print the package version and the code version, and exit.")] = False,
         progress: Annotated[ProgressStyle, typer.Option(
             "--progress", envvar="ACCPLAT_PROGRESS",
             help="Sweep progress on stderr: a bar on a terminal (auto), always a bar, one line per report "
                  "(lines), or none.")] = ProgressStyle.auto):
    """Options shared by every command: where results go, how progress shows; --version."""
    STATE["progress"] = progress.value
    if results_dir.exists() and not results_dir.is_dir():
        fail(f"--results-dir {results_dir}: exists and is not a directory")
    blocker = next((p for p in results_dir.absolute().parents if p.exists() and not p.is_dir()), None)
    if blocker is not None:  # e.g. /some/file/sub: it could never be created
        fail(f"--results-dir {results_dir}: cannot be created, {blocker} is not a directory")
    STATE["results"] = results_dir


def _confined(path: Path, suffix: str) -> Path:
    """A user-given output path, kept inside the results directory: relative paths are taken relative to
    it, and anything that resolves outside it is refused."""
    root = STATE["results"].resolve()
    target = (path if path.is_absolute() else root / path).resolve()
    if target.suffix != suffix:
        fail(f"{path}: must end in {suffix}")
    if root != target and root not in target.parents:
        fail(f"{path}: outside the results directory {root}; give a path inside it (or set --results-dir)")
    return target


class _ProgressLines:
    """The `--progress lines` reporter: the subset of rich's Progress that `_run_one` uses, printing one flushed
    line on stderr whenever the count of finished runs changes."""

    def __init__(self):
        """No task yet."""
        self.name, self.last = "", None

    def __enter__(self):
        """Nothing to set up."""
        return self

    def __exit__(self, *exc):
        """Nothing to tear down."""

    def add_task(self, name, total=None):
        """Remember the experiment's name."""
        self.name = name
        return 0

    def update(self, task, completed, total):
        """One line per new count."""
        if (completed, total) != self.last:
            self.last = (completed, total)
            print(f"{self.name}: {completed}/{total} runs", file=sys.stderr, flush=True)


def _progress():
    """The progress reporter on stderr that `--progress` chose: a rich bar, plain lines, or nothing."""
    style = STATE["progress"]
    if style == "lines":
        return _ProgressLines()
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    shown = style == "bar" or (style == "auto" and sys.stderr.isatty())
    return Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
                    TimeElapsedColumn(), transient=True, disable=not shown)


class _Interrupts:
    """Ctrl-C remembered as well as raised. The KeyboardInterrupt Python raises can be lost when it lands inside
    numba's compiler (seen: a SIGINT during the cold compile, and the sweep ran to the end); the flag is checked
    again between kernel calls and at every progress report, and every kind reports progress before its table
    is written."""

    def __init__(self):
        """No Ctrl-C seen yet."""
        self.seen = False

    def __enter__(self):
        """Install the handler (the previous one comes back on exit)."""
        self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        """Remember the Ctrl-C, then raise as Python's own handler does."""
        self.seen = True
        raise KeyboardInterrupt

    def check(self):
        """Raise KeyboardInterrupt if Ctrl-C came since the run started."""
        if self.seen:
            raise KeyboardInterrupt

    def __exit__(self, *exc):
        """Put the previous handler back."""
        signal.signal(signal.SIGINT, self.previous)


def _run_one(name: str, overrides: list[str], force: bool, yes: bool = False, scheduler: str | None = None) -> tuple:
    """Load and run one experiment with a progress bar; return (experiment, RunResult)."""
    from . import experiments

    exp = experiments.load_experiment(name, overrides)
    return exp, _run_loaded(exp, force, yes, scheduler)


def _run_loaded(exp, force: bool, yes: bool = False, scheduler: str | None = None):
    """Run a resolved experiment with a progress bar; return its RunResult."""
    from . import experiments

    name = exp.name

    def report(done, total):
        """Progress from the kind, and the Ctrl-C check."""
        interrupts.check()
        progress.update(task, completed=done, total=total)

    from .executors import checking

    with _Interrupts() as interrupts, checking(interrupts.check), _progress() as progress:
        task = progress.add_task(name, total=None)
        result = experiments.run(exp, STATE["results"], force=force, yes=yes, scheduler=scheduler, progress=report)
    return result


def _report(name: str, result) -> None:
    """Print what a run did: cache hit or computed, where the table and recording went."""
    if result.note:
        typer.echo(f"{name}: {result.note}", err=True)
    if result.cache_hit:
        typer.echo(f"{name}: cache hit, reused {result.path} (hash {result.hash}); nothing was run")
    else:
        runs = f", {result.kernel_runs} kernel runs" if result.kernel_runs else ""
        typer.echo(f"{name}: computed in {result.wall_s:.1f} s{runs} -> {result.path}")
    if result.recording:
        typer.echo(f"{name}: recording -> {result.recording}" if result.recorded else
                   f"{name}: recording current, kept {result.recording}")


SetOption = Annotated[Optional[list[str]], typer.Option(
    "--set", help="Override a config value, section.key=value (value read as a TOML literal), "
                  "e.g. --set model.vehicles=20 --set leader.profile=steady. Changes the hash.")]


@app.command("list")
@user_errors
def list_cmd():
    """List the experiments, shipped with accplat and in ./experiments (or $ACCPLAT_EXPERIMENTS), with where
    each comes from; a user file that replaces a shipped one of the same name says so."""
    import tomllib

    from . import catalog
    from .config import NeedsData, load

    for entry in catalog.entries().values():
        note = f"  [{entry.path} replaces the shipped {entry.name}]" if entry.shadows else ""
        try:
            exp = load(entry.path, entry.name)
            kind, title = exp.kind, exp.title
        except NeedsData as e:  # its measured file is not here: the file's own words, and how to get the data
            raw = tomllib.loads(entry.path.read_text(encoding="utf-8"))
            kind, title, note = str(raw.get("kind", "")), str(raw.get("title", "")), f"  [{e}]{note}"
        typer.echo(f"{entry.name:12s} {kind:20s} {entry.origin:8s} {title}{note}")
    shipped, user = catalog.folders()
    typer.echo(f"shipped: {shipped}")
    if user is not None:
        typer.echo(f"user:    {user.resolve()}")


@app.command()
@user_errors
def compare(a: Annotated[Path, typer.Argument(help="A results folder (or its manifest.json).")],
            b: Annotated[Path, typer.Argument(help="Another results folder (or manifest.json).")],
            as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False):
    """Compare two reproductions per experiment: identical data; or the same classes (booleans, statuses) with
    the largest float difference per column; or the cells whose class flipped. Exit 0 unless a class flips."""
    from .compare import compare as run_compare
    from .compare import format_report

    result = run_compare(a, b)
    typer.echo(json.dumps(result) if as_json else format_report(result))
    if any(r["verdict"] not in ("identical", "same classes") for r in result.values()):
        raise typer.Exit(1)


@app.command("laws")
@user_errors
def laws_cmd():
    """List the control laws (accplat/laws/), each with its source and its parameters: default, range and unit.
    Choose one with --set model.law=NAME (or `simulate --law NAME`), set a parameter with --set model.NAME=VALUE;
    every law's command then goes through the shared actuator (a_max, b_max, tau, td, xi)."""
    from . import params
    from .config import _range_text
    from .laws import LAWS

    def row(p):
        """One parameter: name, default, range, unit, what it is."""
        rng = _range_text(dict(gt=p.gt, ge=p.ge, le=p.le))
        default = "a_max" if p.default is None else f"{p.default:g}"
        return f"  {p.name:8s} {default:>8s}  {rng:22s} {p.unit or '-':6s} {p.doc}"

    for name, module in LAWS.items():
        typer.echo(module.__doc__.strip().splitlines()[0])
        for p in module.PARAMS:
            typer.echo(row(p))
    typer.echo("actuator (every law):")
    for p in params.ACTUATOR_PARAMS:
        typer.echo(row(p))


@app.command()
@user_errors
def new(name: Annotated[str, typer.Argument(help="The new experiment's name ([a-z0-9_-]+).")],
        from_: Annotated[str, typer.Option("--from", help="The shipped experiment to copy, e.g. fig04.")],
        shadow: Annotated[bool, typer.Option(
            "--shadow", help="Allow NAME to be a shipped experiment's: the copy then replaces the shipped one "
                             "wherever this folder is used (`accplat list` says so).")] = False):
    """Copy a shipped experiment to ./experiments/NAME.toml (or $ACCPLAT_EXPERIMENTS) to edit; never overwrites.

    Then change a number and `accplat run NAME`. NAME must not be a shipped experiment's unless --shadow is given:
    a user file takes precedence over a shipped one of the same name.
    """
    from . import catalog

    path = catalog.copy_shipped(from_, name, shadow=shadow)
    replaces = f" (replaces the shipped {name} here: --shadow)" if shadow and name in catalog.names_in(
        catalog.shipped_dir()) else ""
    typer.echo(f"{name}: copied the shipped {from_} -> {path}{replaces}")


@app.command()
@user_errors
def run(name: Annotated[str, typer.Argument(help="Experiment name, e.g. fig02 (see `accplat list`).")],
        set_: SetOption = None,
        force: Annotated[bool, typer.Option(
            "--force", help="Recompute even if a table for this config exists.")] = False,
        yes: Annotated[bool, typer.Option(
            "--yes", help="Allow a sweep above the work limit (2e10 vehicle-steps).")] = False,
        scheduler: Annotated[Optional[str], typer.Option(
            "--scheduler", envvar="ACCPLAT_SCHEDULER",
            help="Run the sweep's kernel batches on a dask.distributed cluster at this address "
                 "(tcp://host:8786), or 'local' to start a LocalCluster here. Same table, same hash.")] = None):
    """Run an experiment and store its table as results/NAME/<hash>.parquet.

    The hash covers the resolved config (defaults filled in) and the source of the numeric modules, so the same
    config again is a cache hit that runs nothing; any change of value or code is a miss.
    """
    _, result = _run_one(name, set_ or [], force, yes, scheduler)
    _report(name, result)


@app.command()
@user_errors
def plot(name: Annotated[str, typer.Argument(help="Experiment name.")], set_: SetOption = None):
    """Draw results/figures/NAME.png from the stored table of this config (never simulates)."""
    from . import experiments

    exp = experiments.load_experiment(name, set_ or [])
    typer.echo(f"{name}: figure -> {experiments.plot(exp, STATE['results'])[0]}")


@app.command()
@user_errors
def reproduce(force: Annotated[bool, typer.Option(
        "--force", help="Recompute every table, redraw every figure, rewrite every recording.")] = False):
    """Run and plot every experiment of one folder, then write the manifest. Nothing is redone that is current: a
    table of the same config and code, a figure or recording made from it by the same view code (its stamp).

    The folder is $ACCPLAT_EXPERIMENTS, else ./experiments where it exists (in a clone: the paper's figures and
    ext01-ext09), else the experiments shipped with accplat.
    """
    import time

    from . import experiments

    from .config import NeedsData

    start = time.perf_counter()
    done = []
    for name in experiments.reproduce_order(experiments.available()):
        try:
            exp, result = _run_one(name, [], force)
        except NeedsData as e:  # a measured file not here: said, in the manifest too, and the others still built
            typer.echo(f"{name}: {e}")
            done.append((name, e, None))
            continue
        _report(name, result)
        figure = None
        if experiments.has_figure(exp):
            figure, drawn = experiments.plot(exp, STATE["results"], result.stored, force=force)
            typer.echo(f"{name}: figure -> {figure}" if drawn else f"{name}: figure current, kept {figure}")
        done.append((exp, result, figure))
    # the verdicts once every table is in, so that a claim that compares with another experiment's table (ext14b
    # with ext14a's, which comes after it by name) finds it
    entries = [experiments.needs_data_entry(exp, result) if isinstance(result, NeedsData) else
               experiments.manifest_entry(exp, result, figure) for exp, result, figure in done]
    path = experiments.write_manifest(STATE["results"], entries)
    typer.echo(f"reproduce: done in {time.perf_counter() - start:.1f} s; manifest -> {path}")


@app.command()
@user_errors
def view(name: Annotated[str, typer.Argument(help="Experiment name, or a path to an .rrd file.")],
         set_: SetOption = None,
         screenshot: Annotated[Optional[Path], typer.Option(
             "--screenshot", help="Render the recording in the headless Rerun viewer (software Vulkan) to this "
                                  "PNG instead of opening a window.")] = None,
         time_s: Annotated[Optional[float], typer.Option(
             "--time", help="With --screenshot: the time cursor [s] (default: just after the first tab's first "
                            "collision, else the end of its run).")] = None):
    """Open an experiment's Rerun recording (results/NAME/<hash>.rrd) in the Rerun viewer.

    Where no viewer can start (no display), prints the command to run on a machine that has one.
    """
    import shutil
    import subprocess

    from . import experiments

    path = Path(name)
    if path.suffix != ".rrd":
        exp = experiments.load_experiment(name, set_ or [])
        path = experiments.Stored(exp, STATE["results"]).recording
        if not path.is_file():
            fail(f"no recording for {name} with this config; run `accplat run {name}` first")
    elif not path.is_file():
        fail(f"{path}: no such file")
    if screenshot is not None:
        _screenshot(path, screenshot, time_s)
        return
    if time_s is not None:
        fail("--time: only with --screenshot")
    viewer = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(viewer).exists() or not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
                                         or sys.platform in ("darwin", "win32")):
        typer.echo(f"no viewer can start here; open it with: rerun {path}")
        return
    subprocess.Popen([viewer, str(path)])
    typer.echo(f"opened {path} in the Rerun viewer")


def _screenshot(rrd: Path, out: Path, time_s: float | None) -> None:
    """`view --screenshot`: check the arguments, render through the headless viewer, say where it went."""
    from . import viewer

    if out.suffix.lower() != ".png":
        fail(f"--screenshot {out}: must end in .png")
    if not out.parent.is_dir():
        fail(f"--screenshot {out}: directory {out.parent} does not exist")
    if time_s is not None and not (time_s >= 0 and time_s < float("inf")):
        fail(f"--time = {time_s}: allowed a finite time >= 0 [s]")
    reason = viewer.unavailable()
    if reason:
        fail(f"no headless viewer here: {reason}", 1)
    try:
        cap = viewer.screenshot(rrd, out, time_s)
    except viewer.ViewerError as e:
        fail(f"viewer: {e}", 1)
    except OSError as e:
        fail(f"{e.filename or out}: {e.strerror or e}", 1)
    typer.echo(f"screenshot -> {out} (t = {viewer.default_time(rrd) if time_s is None else time_s:g} s, "
               f"{cap.seconds:.1f} s)")


@app.command()
@user_errors
def report(
        screenshots: Annotated[bool, typer.Option(
            "--screenshots/--no-screenshots", help="Include a headless-viewer screenshot of each recording "
                                                   "(cached under results/screenshots/).")] = True,
        readme: Annotated[Optional[Path], typer.Option(
            "--readme", help="Also regenerate the verdict table between the markers in this README.")] = None):
    """Write results/report.html from results/manifest.json (run `accplat reproduce` first): summary, and per
    experiment the paper's statement, figure, verdict and evidence, resolution, recording screenshot, provenance."""
    from . import report as rp

    try:
        entries = rp.load_manifest(STATE["results"])
        out = rp.write_report(STATE["results"], screenshots=screenshots, log=typer.echo)
        if readme is not None:
            changed = rp.write_readme(readme, entries)
            typer.echo(f"report: README verdict table {'updated' if changed else 'already up to date'} in {readme}")
    except rp.ReportError as e:
        fail(str(e))
    except OSError as e:
        fail(f"{e.filename or STATE['results']}: {e.strerror or e}", 1)
    typer.echo(f"report -> {out}")


@app.command()
@user_errors
def show(target: Annotated[str, typer.Argument(
        help="A .parquet result path, or an experiment name (its newest table).")]):
    """Print a stored result's config, hash and provenance (package version, code version, git commit, timings,
    environment: Python and library versions, platform, CPU model and core count)."""
    from . import store

    path = Path(target)
    if not path.suffix == ".parquet":
        from .config import NAME_RE

        if not NAME_RE.match(target):
            fail(f"{target!r}: not a .parquet path or an experiment name")
        path = store.latest(STATE["results"], target)
        if path is None:
            fail(f"no stored table for experiment {target!r} under {STATE['results']}")
    if not path.is_file():
        fail(f"{path}: no such file")
    try:
        meta = store.read_meta(path)
    except Exception as e:  # noqa: BLE001 - any unreadable file is a user-facing error here
        fail(f"{path}: not an accplat result table ({type(e).__name__})")
    typer.echo(json.dumps({"path": str(path), **meta}, indent=2, sort_keys=True))


@app.command()
@user_errors
def status(as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False):
    """Say, for every experiment file, whether its stored table is current, stale (and what changed: config keys
    or code version), missing or corrupt, and whether its figure and recording are older than its table.

    Reads files only, never runs a kernel. Exit code 0 when everything is current, 1 otherwise.
    """
    from .status import format_status, status as status_of, up_to_date

    records = status_of(STATE["results"])
    ok = all(up_to_date(r) for r in records)
    if as_json:
        typer.echo(json.dumps(dict(results_dir=str(STATE["results"]), all_current=ok,
                                   experiments=[dict(r, up_to_date=up_to_date(r)) for r in records]), indent=2))
    else:
        typer.echo(format_status(records))
    if not ok:
        raise typer.Exit(1)


class ModelName(str, Enum):
    simple = "simple"
    general = "general"


class LeaderName(str, Enum):
    square_wave = "square-wave"
    brake_to_stop = "brake-to-stop"
    steady = "steady"
    csv = "csv"


def _doc(cls, name: str) -> str:
    """An option's help: the config field's own doc, capitalised, so the CLI and the TOML fields agree."""
    from .config import field_docs

    text = field_docs(cls)[name]
    return text[:1].upper() + text[1:] + "."


from .config import Leader, Model, Numerics, Perturbation  # noqa: E402  (standard library only: cheap)

Model_ = Annotated[Optional[ModelName], typer.Option(help="simple (Eqs. 2.1-2.3) or general (5.1-5.2); default: "
                                                           "general if tau, td or xi is set")]
Alpha = Annotated[float, typer.Option(help=_doc(Model, "alpha"))]
K = Annotated[float, typer.Option("--k", help=_doc(Model, "k"))]
Hh = Annotated[float, typer.Option("--h", help=_doc(Model, "h"))]


def _davis_option(name: str, flag: str | None = None):
    """An option for one of davis's parameters, unset unless given (another law refuses it)."""
    default = getattr(Model, name)
    return Annotated[Optional[float], typer.Option(*([flag] if flag else []), help=_doc(Model, name) +
                                                   f" Law davis or cacc; default {default:g}.")]
Tau = Annotated[float, typer.Option(help=_doc(Model, "tau") + " 0 or >= dt.")]
Td = Annotated[float, typer.Option(help=_doc(Model, "td") + " A multiple of dt.")]
Xi = Annotated[float, typer.Option(help=_doc(Model, "xi"))]


@app.command()
@user_errors
def simulate(
        model: Model_ = None,
        law: Annotated[str, typer.Option(help=_doc(Model, "law") + " Its parameters: `accplat laws`; set them "
                                         "with --set model.NAME=VALUE.")] = Model.law,
        alpha: _davis_option("alpha") = None, k: _davis_option("k", "--k") = None,
        h: _davis_option("h", "--h") = None,
        a_max: Annotated[float, typer.Option(help=_doc(Model, "a_max"))] = Model.a_max,
        b_max: Annotated[Optional[float], typer.Option(help=_doc(Model, "b_max") + " Commands are clipped to "
                                                       "[-b_max, a_max].")] = None,
        v_max: _davis_option("v_max") = None,
        tau: Tau = Model.tau, td: Td = Model.td, xi: Xi = Model.xi,
        vehicles: Annotated[int, typer.Option(help=_doc(Model, "vehicles"))] = Model.vehicles,
        duration: Annotated[float, typer.Option(help=_doc(Numerics, "duration"))] = Numerics.duration,
        dt: Annotated[float, typer.Option(help=_doc(Numerics, "dt"))] = Numerics.dt,
        leader: Annotated[LeaderName, typer.Option(help=_doc(Leader, "profile"))] = LeaderName.square_wave,
        v0: Annotated[float, typer.Option(help="Leader's (and the platoon's) initial speed [m/s].")] = Leader.v0,
        period: Annotated[float, typer.Option(help=_doc(Leader, "period"))] = Leader.period,
        trace: Annotated[str, typer.Option(help=_doc(Leader, "trace"))] = Leader.trace,
        perturb_vehicle: Annotated[int, typer.Option(help=_doc(Perturbation, "vehicle"))] = Perturbation.vehicle,
        perturb_dx: Annotated[float, typer.Option("--perturb-dx", "--dx", help=_doc(Perturbation, "dx") +
                                                  " On a ring: -5 sets vehicle 1 back by 5 m.")] = Perturbation.dx,
        perturb_dv: Annotated[float, typer.Option("--perturb-dv", "--dv", help=_doc(Perturbation, "dv"))] =
        Perturbation.dv,
        ring: Annotated[Optional[float], typer.Option(
            "--ring", metavar="LENGTH", help="Run on a ring of this circumference [m] instead of the open road: "
                                             "--vehicles N vehicles, vehicle 1 following vehicle N, none scripted "
                                             "(no leader options), starting in the uniform flow plus --dx/--dv.")]
        = None,
        update_order: Annotated[str, typer.Option(help=_doc(Numerics, "update_order"))] = Numerics.update_order,
        speed_floor: Annotated[bool, typer.Option(help=_doc(Numerics, "speed_floor"))] = Numerics.speed_floor,
        collision_threshold: Annotated[float, typer.Option(help=_doc(Numerics, "collision_threshold"))] =
        Numerics.collision_threshold,
        delay_history: Annotated[str, typer.Option(help=_doc(Numerics, "delay_history"))] = Numerics.delay_history,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of a table.")] = False,
        rrd: Annotated[Optional[Path], typer.Option(
            "--rrd", help="Also write the run's time series as a Rerun recording (.rrd) to this path, inside the "
                          "results directory (relative paths are taken from it); open with `rerun PATH`.")] = None,
        rrd_every: Annotated[int, typer.Option(help="Record every n-th step in --rrd.")] = 10,
        yes: Annotated[bool, typer.Option("--yes", help="Allow a run above 2e10 vehicle-steps.")] = False,
        after_collision: Annotated[bool, typer.Option(
            "--after-collision", help="Run on past the first collision to the end (vehicles then pass through each "
                                      "other): the summaries and --rrd cover the whole run, not physics after the "
                                      "crash. Default: stop at the first collision.")] = False,
        members: Annotated[int, typer.Option(
            help="Also run this many ensemble members of the config (each its own noise: set it with --set "
                 "noise.sigma_a=0.1 ...) and report the share that collides, with its Wilson 95 % interval.")] = 1,
        set_: Annotated[Optional[list[str]], typer.Option(
            "--set", help="Override a value of the run's config as in `run`, e.g. a mixed platoon: "
                          "--set 'vehicles=[{index=3, tau=0.5, td=0.3}]' (vehicle 3 with its own lag and "
                          "delay), or noise: --set noise.sigma_a=0.2 --set noise.seed=7.")] = None):
    """Run one platoon with every model parameter as an option and print what happened.

    The options build a `single` experiment (the same config, validation, work limit and hash as an experiment
    file). Reports whether and when a collision (H <= threshold, Eq. 3.1) first occurs and in which vehicle, and
    per vehicle the minimum headway, peak |a| and the speed range. The run stops at the first collision: the
    summaries (and --rrd's recording) cover it up to and including the collision step, unless --after-collision
    is given. Nothing is stored unless --rrd is given.
    """
    from . import config, experiments
    from .kinds import KINDS

    raw = dict(kind="single",
               model=dict(law=law, a_max=a_max, tau=tau, td=td, xi=xi, vehicles=vehicles,
                          **{name: value for name, value in dict(alpha=alpha, k=k, h=h, v_max=v_max,
                                                                  b_max=b_max).items() if value is not None}),
               leader=dict(profile=leader.value, v0=v0, period=period, trace=trace),
               numerics=dict(dt=dt, duration=duration, update_order=update_order, speed_floor=speed_floor,
                             collision_threshold=collision_threshold, delay_history=delay_history),
               perturbation=dict(vehicle=perturb_vehicle, dx=perturb_dx, dv=perturb_dv))
    if ring is not None:
        given = [f"--{name.replace('_', '-')}" for name, value, default in (
            ("leader", leader, LeaderName.square_wave), ("v0", v0, Leader.v0), ("period", period, Leader.period),
            ("trace", trace, Leader.trace)) if value != default]
        if given:
            fail(f"{given[0]}: a ring has no leader (--ring); drop the leader's options")
        raw.pop("leader")
        raw["road"] = dict(kind="ring", length=ring)
    raw = config.apply_overrides(raw, set_ or [])
    if model is None and "model" not in raw["model"]:  # general as soon as any vehicle has a lag, delay or feedback
        tables = [raw["model"], *(v for v in raw.get("vehicles", []) if isinstance(v, dict))]
        lagged = any(t.get(key) not in (None, 0, 0.0) for t in tables for key in ("tau", "td", "xi"))
        model = ModelName.general if lagged else ModelName.simple
    if model is not None:
        raw["model"]["model"] = model.value
    exp = config.resolve(raw, "simulate", base_dir=Path.cwd())
    if rrd is not None:
        rrd = _confined(rrd, ".rrd")
        if rrd_every < 1:
            fail(f"--rrd-every = {rrd_every}: allowed >= 1")
    if members < 1:
        fail(f"--members = {members}: allowed >= 1")
    experiments.check_work(exp, yes, members)
    single = KINDS["single"]
    stop = not after_collision
    on_ring = exp.road.kind == "ring"
    # one run gives both the summary and the recorded time series (the oscillation's standard deviations and a
    # ring's readings need the rows)
    every = rrd_every if rrd is not None or on_ring else single.SERIES_EVERY
    ensemble = single.ensemble(exp, members, stop)[1] if members > 1 else {}
    traj = single.trajectory(exp, every=every, stop_at_collision=stop)
    table, info = single.columns(exp, traj), single.outcome(traj)
    if rrd is not None:
        experiments.write_recording(exp, single.summary(exp, traj)[0], rrd, experiments.key(exp), every=rrd_every,
                                    known={"run": traj})
    stopped = bool(info["collided"]) and stop
    out = dict(collided=info["collided"], diverged=info["diverged"], collision_time=info["collision_time"],
               collision_vehicle=info["collision_vehicle"], stopped_at_collision=stopped,
               min_headway=float(table["min_headway"].min()),
               **{name: table[col].tolist() for name, col in (
                   ("min_headway_per_vehicle", "min_headway"), ("peak_abs_acceleration", "peak_abs_a"),
                   ("min_speed", "min_speed"), ("max_speed", "max_speed"))},
               **single.oscillation(traj), **ensemble)
    if on_ring:
        from .kinds import ring

        out.update(road="ring", ring_length=exp.road.length, **ring.simulate_readings(exp, traj))
    if rrd is not None:
        out["recording"] = str(rrd)
    if as_json:
        typer.echo(json.dumps(out))
        return
    if rrd is not None:
        typer.echo(f"recording -> {rrd}")
    if info["diverged"]:
        verdict = "NUMERICAL FAILURE (non-finite state): reduce dt or the gains"
    elif info["collided"]:
        verdict = f"COLLISION at t = {info['collision_time']:.2f} s, vehicle {info['collision_vehicle']}"
    else:
        verdict = "no collision"
    typer.echo(f"{verdict}; minimum headway {out['min_headway']:.4g} m")
    if ensemble:
        typer.echo(f"{members} members: collision probability {ensemble['collision_probability']:.3g} "
                   f"(95 % interval {ensemble['collision_probability_low']:.3g} to "
                   f"{ensemble['collision_probability_high']:.3g})")
    if on_ring:
        wave = out["wave_speed_kmh"]
        typer.echo(f"ring of {exp.road.length:g} m: headway spread at the end {out['headway_spread_end']:.4g} m; "
                   + (f"a jam travelling at {wave:+.1f} km/h, {out['stops']} stops in the last "
                      f"{out['window_s']:g} s" if out["jam"] and wave is not None else "no jam"))
    if stopped:
        typer.echo("stopped at the collision: the numbers below cover the run up to it (--after-collision: run on)")
    elif info["collided"]:
        typer.echo("ran on after the collision (--after-collision): vehicles pass through each other, and the "
                   "numbers below include the run after the crash")
    typer.echo(f"{'vehicle':>7} {'min H [m]':>11} {'at t [s]':>9} {'peak|a|':>8} {'min v':>8} {'max v':>8}")
    for n, min_h, at, peak, v_lo, v_hi in zip(*(table[c] for c in ("vehicle", "min_headway", "min_headway_time",
                                                                    "peak_abs_a", "min_speed", "max_speed"))):
        typer.echo(f"{n:7d} {min_h:11.4g} {at:9.2f} {peak:8.4f} {v_lo:8.3f} {v_hi:8.3f}")


TraceFormat = Annotated[str, typer.Option("--format", help="The trace's format (default: detected from the file): "
                                                          "tidy, openacc, ared, ngsim_chain, ngsim.")]
Span = Annotated[str, typer.Option(help="Only this part of the trace: T0:T1 in the file's own seconds, both ends "
                                        "included.")]
MinStretch = Annotated[float, typer.Option(help="The shortest stretch kept [s]: a trace splits at missing samples "
                                                "and at gaps <= 0.")]
Circumference = Annotated[float, typer.Option(help="A ring trace's circumference [m] (0: the format's default, "
                                                   "ARED 260 m, checked for plausibility).")]
DataDir = Annotated[Optional[Path], typer.Option(
    "--data-dir", help="Where a FILE not found as given is looked for (default: $ACCPLAT_DATA, else the user cache "
                       "folder accplat/data; `accplat data list`).")]


class _SweepDefaults:
    """The calibration sweep's declared defaults (accplat.kinds.calibration.Sweep), loaded when first asked."""

    def __getattr__(self, name):
        from .kinds.calibration import Sweep

        return getattr(Sweep(), name)


_SWEEP = _SweepDefaults()


@app.command()
@user_errors
def traces(
        file: Annotated[str, typer.Argument(help="A measured trace: a file or an ARED folder, as a path or relative "
                                                 "to the data directory (docs/data.md).")],
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (docs/data.md has its keys).")]
        = False,
        to: Annotated[Optional[Path], typer.Option(
            "--to", help="Write the trace in the tidy form (gap and the vehicle ahead included) to this .parquet, "
                         "the source's sha256 in its metadata.")] = None,
        trace_format: TraceFormat = "",
        columns: Annotated[str, typer.Option(help="A tidy trace's column names where they differ: "
                                                  "time=Time,speed=Speed1,...")] = "",
        span: Span = "",
        min_stretch: MinStretch = 20.0,
        circumference: Circumference = 0.0,
        length: Annotated[float, typer.Option(
            "--D", help="Vehicle length plus margin D [m] for gaps from positions where the data do not give the "
                        "leader's length (the model's D).")] = 5.0,
        data_dir: DataDir = None):
    """What a measured trace is: its format, time span, sampling interval, road, the stretches a fit would use, and
    per vehicle its samples, speed, gap and acceleration ranges, where its gap comes from, and why a vehicle that
    cannot be fitted is left out."""
    from . import config, data
    from . import traces as tr
    from .kinds.calibration import Sweep, read_options

    path = data.resolve(file, data_dir)
    sweep = config.build_section(Sweep, "sweep", dict(format=trace_format, columns=columns, span=span,
                                                      min_stretch=min_stretch, circumference=circumference))
    D = config.build_section(Model, "model", dict(D=length)).D
    trace = tr.read(path, read_options(sweep))
    window = tr.parse_span(sweep.span)
    if window is not None:
        trace = trace.span(*window)
    info = tr.summary(trace, D, sweep.min_stretch)
    if to is not None:
        _write_tidy(trace, D, to)
        info["written"] = str(to)
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    road = f"ring of {info['circumference']:g} m" if info["road"] == "ring" else "open road"
    typer.echo(f"{info['path']}: {info['format']}, {info['t_start']:g} to {info['t_end']:g} s every "
               f"{info['dt']:.4g} s ({1 / info['dt']:.3g} Hz), {len(info['vehicles'])} vehicles, {road}")
    for note in info["notes"]:
        typer.echo(f"  note: {note}")
    typer.echo(f"  {'vehicle':>7} {'label':<18} {'ahead':>5} {'length':>6} {'missing':>7} {'speed m/s':>13} "
               f"{'gap m':>15} {'accel m/s2':>13}  gap from   stretches")

    def span_of(lo, hi, digits=1):
        return "-" if lo is None else f"{lo:.{digits}f}..{hi:.{digits}f}"

    for v in info["vehicles"]:
        own = v["stretches"]
        typer.echo(f"  {v['number']:>7} {v['label'][:18]:<18} {'-' if v['ahead'] is None else v['ahead']:>5} "
                   f"{'-' if v['length'] is None else format(v['length'], '.2f'):>6} {v['missing_share']:>7.1%} "
                   f"{span_of(v['speed_min'], v['speed_max']):>13} {span_of(v['gap_min'], v['gap_max']):>15} "
                   f"{span_of(v['accel_min'], v['accel_max'], 2):>13}  {v['gap_source'] or '-':<9}  "
                   + (f"{len(own)}, {sum(s['seconds'] for s in own):.0f} s" if v["fittable"] else
                      f"left out: {v['left_out']}"))
        extra = [f"{v['gaps_nonpositive']} gaps <= 0"] if v["gaps_nonpositive"] else []
        extra += [f"{v['speeds_clipped']} negative speeds set to 0"] if v["speeds_clipped"] else []
        if extra:
            typer.echo(f"  {'':>7} {'; '.join(extra)}")
    shared = info["stretches"]
    typer.echo(f"a shared fit (--follower 0) simulates vehicles {', '.join(map(str, info['chain'][1:])) or 'none'} "
               f"behind vehicle {info['chain'][0]}: {len(shared)} stretch(es) of at least {info['min_stretch']:g} s, "
               f"{sum(s['seconds'] for s in shared):.0f} s in all")
    if to is not None:
        typer.echo(f"traces: tidy table -> {to}")


def _write_tidy(trace, D: float, to: Path) -> None:
    """`accplat traces --to`: the tidy table, atomically, with the source in its metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from . import traces as tr
    from .store import atomic_write_bytes

    if to.suffix.lower() not in (".parquet", ".pq"):
        fail(f"--to {to}: allowed a .parquet file")
    meta = dict(source=trace.path, source_sha256=trace.sha256, format=trace.format, road=trace.road,
                circumference=trace.circumference, D=D)
    table = pa.Table.from_pandas(tr.tidy_frame(trace, D), preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           b"accplat.trace": json.dumps(meta, sort_keys=True).encode()})
    atomic_write_bytes(to, lambda tmp: pq.write_table(table, tmp))


@app.command()
@user_errors
def calibrate(
        trace: Annotated[Optional[str], typer.Argument(
            help="The measured trace: a file or an ARED folder in any format of `accplat traces` (docs/data.md), as "
                 "a path or relative to the data directory. Leave it out with --ring.")] = None,
        law: Annotated[str, typer.Option(help="The law to fit (`accplat laws`); several, comma-separated "
                                              "(linear_acc,davis,idm), are each fitted and ranked per car, with "
                                              "--follower all or N.")] = "davis",
        fit: Annotated[str, typer.Option(help="The parameters to fit, comma-separated, e.g. alpha,k,h (default: "
                                              "the law's own parameters, e.g. davis alpha,k,h).")] = "",
        bounds: Annotated[str, typer.Option(
            help="Search ranges NAME=LO:HI,... inside each parameter's declared range (default: its fit range, "
                 "`docs/calibration.md`).")] = "",
        objective: Annotated[str, typer.Option(help="The RMSE minimised: gap (default), speed, or mixed (both, "
                                                    "each over its measured RMS).")] = "gap",
        follower: Annotated[str, typer.Option(help="0: the first vehicle's unbroken chain of followers, one "
                                                   "parameter set, behind it; N: vehicle N (the file's own number) "
                                                   "alone behind the recorded vehicle directly ahead of it; all: "
                                                   "every car so, each its own fit (docs/platoons.md).")] = "0",
        validate: Annotated[float, typer.Option(help="Hold back this share of the trace, at its end, and report "
                                                     "the fit's RMSE there (e.g. 0.3).")] = 0.0,
        columns: Annotated[str, typer.Option(help="A tidy trace's column names where they differ: "
                                                  "time=Time,speed=Speed1,...")] = "",
        trace_format: TraceFormat = "",
        span: Span = "",
        min_stretch: MinStretch = 20.0,
        circumference: Circumference = 0.0,
        data_dir: DataDir = None,
        seed: Annotated[int, typer.Option(help="The seed of the search and of the bootstrap.")] = 0,
        ring: Annotated[Optional[float], typer.Option(
            "--ring", metavar="LENGTH", help="Fit ring readings instead of a trace: a ring of this circumference "
                                             "[m], with --vehicles and --target.")] = None,
        vehicles: Annotated[Optional[int], typer.Option(help="Vehicles on the ring (default 22).")] = None,
        target: Annotated[str, typer.Option(help="Ring readings to reach, NAME=VALUE,..., e.g. "
                                                 "wave_speed_kmh=-20.")] = "",
        set_: Annotated[Optional[list[str]], typer.Option(
            "--set", help="Any other value of the fit's config, e.g. --set model.D=4.5 --set numerics.dt=0.05 "
                          "--set sweep.popsize=20 (fixed parameters of the law: --set model.v_max=30).")] = None,
        as_json: Annotated[bool, typer.Option("--json", help="Print the report as one JSON object.")] = False,
        force: Annotated[bool, typer.Option("--force", help="Fit again even if this fit is stored.")] = False,
        yes: Annotated[bool, typer.Option("--yes", help="Allow a fit above 2e10 vehicle-steps.")] = False):
    """Fit a law's parameters to a measured car-following trace (or a ring's readings to a target).

    The leader is driven by its recorded speed (linear between samples); the followers start from their recorded
    gap and speed and run at the model's dt; the fit minimises the RMSE at the trace's sample times by
    differential evolution (each generation one kernel batch) and an L-BFGS-B polish. The fit is stored as
    results/calibrate/<hash>.parquet (the trace's sha256 in its metadata) with a Rerun recording; the report
    gives the parameters, their bootstrap uncertainty, the RMSEs, the validation RMSE and the fitted law's string
    stability at the trace's mean speed. docs/calibration.md has the method and its limits.
    """
    from . import api, config, data, experiments

    path = None if trace is None else data.resolve(trace, data_dir)
    extra = {k: v for k, v in dict(format=trace_format, span=span, min_stretch=min_stretch,
                                   circumference=circumference).items() if v != getattr(_SWEEP, k)}
    raw = api.calibration_config(path, law, fit, bounds=bounds, objective=objective, follower=follower,
                                 validate=validate, columns=columns, seed=seed, ring=ring, vehicles=vehicles,
                                 target=target, options=extra)
    exp = config.resolve(config.apply_overrides(raw, set_ or []), "calibrate", base_dir=Path.cwd())
    result = _run_loaded(exp, force, yes)
    meta = result.stored.meta
    report = {k: meta[k] for k in api.report_keys(exp) if k in meta}
    if as_json:
        typer.echo(json.dumps(dict(report, table=str(result.path), recording=str(result.recording) if
                                   result.recording else None, hash=result.hash, cache_hit=result.cache_hit)))
        return
    _report("calibrate", result)
    if exp.kind == "platoon_fit":
        _platoon_report(report)
        fig, _ = experiments.plot(exp, STATE["results"], result.stored)
        typer.echo(f"calibrate: figure -> {fig}")
        return
    from .kinds.calibration import names

    if report.get("followers"):
        sources = sorted({dict(recorded="the recorded gap", positions="the gap from positions").get(g, g)
                          for g in report["gap_source"].values()})
        parts = report["stretches"]
        typer.echo(f"fitted vehicle(s) {', '.join(map(str, report['followers']))} behind recorded vehicle "
                   f"{report['leader']} ({report['format']}), on {' and '.join(sources)}, over "
                   f"{len(parts)} stretch(es): " + ", ".join(f"{a:g}-{b:g} s" for a, b in parts[:6])
                   + (f", ... ({len(parts) - 6} more)" if len(parts) > 6 else ""))

    width = max(len(n) for n in report["parameters"])
    unc = report.get("uncertainty") or {}
    for n in names(exp):
        u = unc.get(n)
        typer.echo(f"  {n:>{width}} = {report['parameters'][n]:.6g}" + (f"  +- {u:.2g}" if u is not None else "") +
                   f"  (searched {report['bounds'][n][0]:g} to {report['bounds'][n][1]:g}"
                   + (", AT ITS BOUND: the optimum may lie outside" if n in report.get("at_bounds", ()) else "")
                   + ")")
    if "rmse_gap" in report:
        typer.echo(f"RMSE gap {report['rmse_gap']:.4g} m, speed {report['rmse_speed']:.4g} m/s over the fitted "
                   f"part ({report['samples_fit']} samples)")
        if report.get("validation"):
            v = report["validation"]
            typer.echo(f"validation (the last {v['share']:.0%}): RMSE gap {v['rmse_gap']:.4g} m, speed "
                       f"{v['rmse_speed']:.4g} m/s")
        if report.get("td_profile"):
            typer.echo("td profile (objective at each delay): " + ", ".join(
                f"{r['td']:g} s: {r['objective']:.4g}" for r in report["td_profile"]))
        for name, r in (report.get("limits_raised") or {}).items():
            typer.echo(f"{name} raised for the fit to {r['fit']:.3g} m/s2: the model's {r['model']:g} is below the "
                       f"recorded {r['recorded']:.3g} m/s2 (keep it with --set model.{name}=...)")
        for a, b in report.get("confounded") or ():
            r = report["correlation"][a][b]
            typer.echo(f"{a} and {b} are not told apart by this trace (bootstrap correlation {r:+.3f})")
        from .calibrate import verdict_text

        typer.echo(verdict_text(report))
        typer.echo(f"uncertainty: {report['uncertainty_method']}")
    else:
        got = ", ".join(f"{k} = {v:.4g}" if v is not None else f"{k}: none" for k, v in
                        (report.get("readings") or {k: None for k in report["targets"]}).items())
        if report["reached"]:
            typer.echo(f"target reached within {report['tolerance']:g}: {got} (distance {report['distance']:.3g})")
        elif report["distance"] is None:
            typer.echo(f"no parameters in the ranges give the readings at all ({got}): no target reached")
        else:
            typer.echo(f"target NOT reached: the closest within the ranges gives {got}, distance "
                       f"{report['distance']:.3g} (tolerance {report['tolerance']:g})")
    typer.echo(f"the search: {report['evaluations']} kernel runs in {report['seconds']:.1f} s")
    fig, _ = experiments.plot(exp, STATE["results"], result.stored)
    typer.echo(f"calibrate: figure -> {fig}")


def _platoon_report(report: dict) -> None:
    """Every car's fit as a table: per car and law its rank, RMSEs, verdict and parameters."""
    from .calibrate import verdict_text

    val = "validation " if report["ranked_by"].startswith("validation") else ""
    typer.echo(f"{len(report['cars'])} car(s) fitted, each behind its recorded leader, by "
               f"{', '.join(report['laws'])}; laws ranked by the {report['ranked_by']}")
    typer.echo(f"  {'car':>4} {'label':<18} {'law':<12} rank {val + 'rmse gap m':>20} {'speed m/s':>9}  "
               f"{'verdict':<13} parameters")
    for car in report["cars"]:
        for f in car["fits"]:
            v = f.get("validation") or {}
            gap, speed = (v.get("rmse_gap"), v.get("rmse_speed")) if val else (f["rmse_gap"], f["rmse_speed"])
            verdict = {True: "stable", False: "unstable", None: "-"}.get(f["string_stable"], f["string_stable"])
            params = ", ".join(f"{k}={x:.3g}" for k, x in f["parameters"].items())
            edge = f" (at a bound: {', '.join(f['at_bounds'])})" if f.get("at_bounds") else ""
            typer.echo(f"  {car['number']:>4} {car['label'][:18]:<18} {f['law']:<12} {f['rank']:>4} {gap:>20.4g} "
                       f"{speed:>9.4g}  {verdict:<13} {params}{edge}")
    for car in report["cars"]:
        typer.echo(f"car {car['number']} ({car['law']}): {verdict_text(car)}")
    for c in report["left_out"]:
        typer.echo(f"car {c['number']} ({c['label']}) left out: {c['why']}")
    typer.echo(f"the fits: {report['kernel_runs']} kernel runs in {report['seconds']:.1f} s")


@app.command()
@user_errors
def bench(quick: Annotated[bool, typer.Option("--quick", help="Kernel, law, single-run and baseline rows only, in "
                                              "about 100 s on 2 cores, numba's cold compile included (the "
                                              "`reproduce` fields are null).")] = False,
          repeats: Annotated[int, typer.Option(help="Repeats per measurement; the table shows medians.")] = 3):
    """Measure kernel throughput (vehicle-steps per second) beside the NumPy and pure-Python baselines (and SUMO
    where the `bench` extra is installed), JIT and start-up times, and `make reproduce` wall time and memory.

    Prints a table with the ratios and the targets, and writes results/bench.json.
    """
    from .bench import format_table, run_bench

    if repeats < 1:
        fail(f"--repeats = {repeats}: allowed >= 1")
    typer.echo(format_table(run_bench(quick=quick, repeats=repeats, results_dir=STATE["results"])))


@app.command()
@user_errors
def stability(alpha: Alpha = 2.0, k: K = 1.0, h: Hh = 1.0, tau: Tau = 0.0, td: Td = 0.0, xi: Xi = 0.0,
              as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False):
    """Linear string stability of the follower loop G(s) (see accplat.stability).

    String stable = internally stable (no root of tau s^3 + s^2 + e^{-s td}(xi s^2 + (alpha+k) s + alpha/h) in
    Re s >= 0) and sup over omega of |G(i omega)| <= 1.
    """
    from . import stability as st
    from .config import build_section

    build_section(Model, "model", dict(alpha=alpha, k=k, h=h, tau=tau, td=td, xi=xi))
    r = st.analyse(alpha, k, h, tau, td, xi)
    out = dict(string_stable=bool(r["string_stable"]), internally_stable=bool(r["internally_stable"]),
               peak_gain=float(r["peak_gain"]), peak_frequency=float(r["peak_omega"]),
               low_frequency_stable=bool(r["low_frequency_stable"]), unstable_roots=int(r["unstable_roots"]))
    if td == 0:
        tm = float(st.tau_max(alpha, k, h, xi))
        out["tau_max_at_td0"] = None if tm != tm else tm
    if as_json:
        typer.echo(json.dumps(out))
        return
    typer.echo("string stable" if out["string_stable"] else "NOT string stable")
    for key, value in out.items():
        typer.echo(f"  {key}: {value}")


from .cli_ring import closed_ring as _closed_ring  # noqa: E402  (the closed ring from fitted drivers)

app.command("closed-ring")(user_errors(_closed_ring))

from .cli_replay import replay as _replay  # noqa: E402  (a measured platoon replayed from its fits)

app.command("replay")(user_errors(_replay))


from . import cli_transfer  # noqa: E402

app.command("transfer")(user_errors(cli_transfer.transfer))
