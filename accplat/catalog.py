"""Where experiments come from: the paper's, shipped inside the package, and the user's own folder.

Shipped: the package data `accplat/_experiments`, found through `importlib.resources`. In the repository that is a
symlink to the top-level `experiments/` (one copy of each TOML, edited there); an installed wheel carries the files
themselves. User: `$ACCPLAT_EXPERIMENTS`, else `./experiments` when it exists. A user file adds an experiment and,
for a name the package also ships, takes precedence; the catalog records the shadowed file so that `accplat list`
says so. In a clone, `./experiments` *is* the shipped folder, so nothing is counted twice.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .config import ConfigError, NAME_RE

SHIPPED = "shipped"
USER = "user"


@dataclass(frozen=True)
class Entry:
    """One experiment the catalog knows: its TOML file, where it comes from, and the shipped file it hides."""

    name: str
    path: Path
    origin: str  # SHIPPED or USER
    shadows: Path | None = None  # the shipped file of the same name, when a user file takes precedence


def shipped_dir() -> Path:
    """The folder of the shipped experiment files. An installed accplat is a folder on disk (as pip installs it,
    and as `store.code_version` also reads its source), so the resource is a real directory."""
    return Path(str(resources.files(__package__).joinpath("_experiments"))).resolve()


def user_dir() -> Path | None:
    """$ACCPLAT_EXPERIMENTS if set (it must be a directory), else ./experiments if it is one, else None."""
    env = os.environ.get("ACCPLAT_EXPERIMENTS")
    if env:
        path = Path(env)
        if not path.is_dir():
            raise ConfigError(f"ACCPLAT_EXPERIMENTS = {env!r}: not a directory")
        return path
    here = Path.cwd() / "experiments"
    return here if here.is_dir() else None


def folders() -> tuple[Path, Path | None]:
    """The shipped folder and the user folder, or None for the latter when there is none or it is the shipped
    folder itself (a clone's ./experiments, which the package data links to)."""
    shipped, user = shipped_dir(), user_dir()
    return shipped, (None if user is None or user.resolve() == shipped else user)


def primary_dir() -> Path:
    """The folder `accplat reproduce` runs: the user folder where there is one, else the shipped one."""
    return user_dir() or shipped_dir()


def names_in(directory: Path) -> list[str]:
    """The experiment names (file stems) of the *.toml files in `directory`, sorted. A file whose name is not a
    valid experiment name, or two that differ only in case, is an error rather than something silently skipped."""
    names = sorted(p.stem for p in directory.glob("*.toml"))
    for name in names:
        if not NAME_RE.match(name):
            raise ConfigError(f"{directory / (name + '.toml')}: experiment names must match [a-z0-9_-]+")
    lowered = [n.lower() for n in names]
    if len(set(lowered)) != len(lowered):
        raise ConfigError(f"{directory}: two experiment files differ only in case")
    return names


def entries() -> dict[str, Entry]:
    """Every experiment by name, shipped and user together; for a name in both, the user file wins and the entry
    names the shipped file it shadows."""
    shipped, user = folders()
    found = {n: Entry(n, shipped / f"{n}.toml", SHIPPED) for n in names_in(shipped)}
    if user is not None:
        for n in names_in(user):
            hidden = found[n].path if n in found else None
            found[n] = Entry(n, user / f"{n}.toml", USER, hidden)
    return dict(sorted(found.items()))


def find(name: str) -> Entry:
    """The catalog entry of `name`; a ConfigError naming the available ones if there is none."""
    if not NAME_RE.match(name):
        raise ConfigError(f"experiment name {name!r}: must match [a-z0-9_-]+")
    known = entries()
    if name not in known:
        raise ConfigError(f"experiment {name!r}: unknown; available: {', '.join(known) or 'none'}")
    return known[name]


def _absolute_files(text: str, folder: Path) -> str:
    """A TOML text whose `trace = "relative/path"` lines name their file under `folder` by its absolute path."""
    import json
    import re

    def absolute(m):
        """One trace line, its path made absolute (a JSON string is a TOML basic string)."""
        path = Path(json.loads(m.group(2)))
        return m.group(1) + (json.dumps(str((folder / path).resolve())) if not path.is_absolute() else m.group(2))
    return re.sub(r'^(trace\s*=\s*)("[^"\n]*")', absolute, text, flags=re.M)


def copy_shipped(source: str, name: str, directory: Path | None = None, shadow: bool = False) -> Path:
    """Copy the shipped experiment `source` to `directory`/`name`.toml (default: the user folder,
    $ACCPLAT_EXPERIMENTS or ./experiments, created if missing) and return the new path.

    Refuses an invalid name, an unknown source, an existing target, and the name of a shipped experiment unless
    `shadow` (a user file of that name takes the shipped one's place, see `entries`: asked for, never by
    accident). A file the experiment names relative to its own folder (a calibration's `trace = "traces/..."`) is
    named by its absolute path in the copy, so that the copy finds it from anywhere. The copy is written to a temp
    file and hard-linked into place, which fails rather than overwrites if the target appeared meanwhile: no
    partial file under the final name, no temp file left behind.
    """
    if not NAME_RE.match(name):
        raise ConfigError(f"NAME = {name!r}: must match [a-z0-9_-]+")
    shipped = shipped_dir()
    if not NAME_RE.match(source) or not (shipped / f"{source}.toml").is_file():
        raise ConfigError(f"--from {source!r}: not a shipped experiment; allowed: {', '.join(names_in(shipped))}")
    if not shadow and (shipped / f"{name}.toml").is_file():
        raise ConfigError(f"NAME = {name!r}: a shipped experiment's name; the copy would replace the shipped {name} "
                          f"wherever this folder is used; choose another NAME, or pass --shadow to mean it")
    if directory is None:
        env = os.environ.get("ACCPLAT_EXPERIMENTS")
        directory = Path(env) if env else Path.cwd() / "experiments"
    target = directory / f"{name}.toml"
    if target.exists():
        raise ConfigError(f"{target}: already exists; choose another NAME or remove the file")
    if directory.exists() and not directory.is_dir():
        raise ConfigError(f"{directory}: exists and is not a directory")
    # Our pid in the temp name: a file of that name can only be a dead writer's leftover, safe to replace.
    tmp = directory / f".{target.name}.{os.getpid()}.tmp"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tmp.write_text(_absolute_files((shipped / f"{source}.toml").read_text(encoding="utf-8"), shipped),
                       encoding="utf-8")
        os.link(tmp, target)
    except OSError as e:
        if isinstance(e, FileExistsError) and Path(e.filename2 or e.filename) == target:
            raise ConfigError(f"{target}: already exists; choose another NAME or remove the file") from None
        raise ConfigError(f"{e.filename or directory}: cannot write: {e.strerror}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return target
