"""Measured car-following datasets: their catalogue, the data directory that holds them, and fetching them.

The data are other people's recordings; they never live in the repository. A data directory holds one folder per
dataset, `<data_dir>/<dataset>/<local name>` (or the same name + `.gz`), the layout of the shared copy that
`ACCPLAT_DATA` may point at as it is. Every catalogued file carries the sha256 of its *uncompressed* content as its
origin publishes it, so a gzipped copy checks against the same hash. `fetch` downloads from the origin's pinned
commit through pooch (temp file, hash check, atomic rename). Standard library only at import time: the trace
readers import this module for `check_catalogued`; pooch is imported inside `fetch`. docs/data.md.
"""

from __future__ import annotations

import gzip
import hashlib
import os
import re
import sys
import zlib
from pathlib import Path
from urllib.parse import quote

from .config import ConfigError

ENV = "ACCPLAT_DATA"
BASE_URL = "https://raw.githubusercontent.com"
_CHUNK = 1 << 20  # hashing and downloading stream in chunks: no whole file in memory
_TIMEOUT_S = 60  # per connection attempt and per read gap, not for the whole file

# Plain data: the datasets of the shared copy (its README and SHA256SUMS), each from one pinned commit of one
# GitHub repository. A file's "name" is its name in <data_dir>/<dataset>/, "origin_path" its path in the repository
# at that commit, "sha256" the hash of its content as published there (uncompressed).
CATALOGUE: dict[str, dict] = {
    "openacc_zalazone": {
        "title": "Commercial ACC platoons (JRC OpenACC, ZalaZone campaign)",
        "origin": {"repo": "thibault-charlottin/ACC-platoon-fuel-consumption",
                   "commit": "8781ec31a976113210a9809b98345c76594c3896",
                   "path": "data/OpenACC_data/<setting>/<file>"},
        "licence": "JRC open data (usually CC BY 4.0; the catalogue page was not checked); cite the paper",
        "citation": "Makridis, Mattas, Anesiadou, Ciuffo (2021), \"OpenACC. An open database of car-following "
                    "experiments to study the properties of commercial ACC systems\", Transportation Research "
                    "Part C 125, 103047. JRC Data Catalogue dataset 9702c950-c80f-4d2f-982f-44d06ea0009f.",
        "files": [
            {"name": "long_setting__dynamic_part2.csv",
             "origin_path": "data/OpenACC_data/long_setting/dynamic_part2.csv",
             "sha256": "5b0175af84927301b892059090d325c3fd98a26860a8726c665cffd0b47c6ab4"},
            {"name": "medium_setting__dynamic_part8.csv",
             "origin_path": "data/OpenACC_data/medium_setting/dynamic_part8.csv",
             "sha256": "19d9cac317dfc37934d3e5b96dc121de9697abf3e6e7425dd499134c4c4c16f3"},
            {"name": "mixed__dynamic_part7.csv",
             "origin_path": "data/OpenACC_data/mixed/dynamic_part7.csv",
             "sha256": "5d6dab96f35ac9da3d623ba4a5d311fbf0accb25bab8e52bce495dec5236e04f"},
            {"name": "no_ACC__handling_part40.csv",
             "origin_path": "data/OpenACC_data/no_ACC/handling_part40.csv",
             "sha256": "d6a41ac1a315d6d73723cae3de2189d807e195d9a2495e40383f745b6b110d1d"},
            {"name": "short_setting__dynamic_part10.csv",
             "origin_path": "data/OpenACC_data/short_setting/dynamic_part10.csv",
             "sha256": "275234be07aea5f64066c9e6406363d968cc2310240601fd0dd3822074b17601"},
            {"name": "short_setting__dynamic_part12.csv",
             "origin_path": "data/OpenACC_data/short_setting/dynamic_part12.csv",
             "sha256": "0b7aa72b809023b45df319005dcb9c3673d236bf084cb5bcfb60cf996fd5095e"},
        ],
    },
    "ared_ring_expA": {
        "title": "20 human drivers on a ring (Arizona Ring Experiments Dataset, experiment A)",
        "origin": {"repo": "georgegunter/Car-Following-Stability-Analysis",
                   "commit": "e580e59f502c7133de6229c3a40e15ccf0884336",
                   # the folder is spelt so at the origin
                   "path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_<k>_Experiment_A.csv"},
        "licence": "not stated in the source; cite the dataset",
        "citation": "Wu, Stern, Cui, Delle Monache, Bhadani, Bunting, Churchill, Hamilton, Piccoli, Seibold, "
                    "Sprinkle, Work (2018), \"The Arizona Ring Experiments Dataset (ARED)\", "
                    "doi 10.15695/vudata.cee.2.",
        "files": [
            {"name": "Vehicle_1_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_1_Experiment_A.csv",
             "sha256": "6fee554746dd2b91a4a2223ab51cce93692908beaca67ae1de645c1b96af1907"},
            {"name": "Vehicle_2_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_2_Experiment_A.csv",
             "sha256": "6ff6b4eb516f716deb30337a2f7a0e2b7633edd2f906a64c6332cd51fc764fcb"},
            {"name": "Vehicle_3_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_3_Experiment_A.csv",
             "sha256": "f25e90b11be4bc3160387169170248aa0ca320ebc60bde5fde8c0aaed16446e8"},
            {"name": "Vehicle_4_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_4_Experiment_A.csv",
             "sha256": "7169eb9bc8de122a95d07c51d69f6d828c937613d6748765a451e7b18f7d501a"},
            {"name": "Vehicle_5_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_5_Experiment_A.csv",
             "sha256": "eb29ebaee391a7cae8258fa94b5f8cf81a63c9902c3956ea3f91e82c26fb291d"},
            {"name": "Vehicle_6_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_6_Experiment_A.csv",
             "sha256": "c663080ddd1de85b978e94e8478a38933b6557741cbb1df1e35eb4e355334f57"},
            {"name": "Vehicle_7_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_7_Experiment_A.csv",
             "sha256": "ff08a84985cf320b22969702b842d65686ac3f2d2bdff77e81190e6b1f1b2dc1"},
            {"name": "Vehicle_8_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_8_Experiment_A.csv",
             "sha256": "07ba31666ce57a5730d14f576da4487b3f988d6eecb60ef04802efeb5a1b7366"},
            {"name": "Vehicle_9_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_9_Experiment_A.csv",
             "sha256": "715be53c8e0f8f9072ac5f9e71daaf05e4bb5fb34e5ce14ea834386bdd44cc36"},
            {"name": "Vehicle_10_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_10_Experiment_A.csv",
             "sha256": "fcbe35dd9d73e7eb31b9d4094415f0d652f9763a7b6ddb07163f0ac473f42c05"},
            {"name": "Vehicle_11_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_11_Experiment_A.csv",
             "sha256": "050768b2a11d13cb547f7ff5146ed2753d91691a7eb32069520732efc873f9cd"},
            {"name": "Vehicle_12_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_12_Experiment_A.csv",
             "sha256": "39cad8ac481ab4f11d5779bf2e42f9d51beff6c9efe306937b811abbd2726c0b"},
            {"name": "Vehicle_13_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_13_Experiment_A.csv",
             "sha256": "071faf27beb91a9ecb730156d80bf3fd7903d62cbbba99da4637379d6c5a9db6"},
            {"name": "Vehicle_14_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_14_Experiment_A.csv",
             "sha256": "444de3c64f3e96468cf7ebb187947db0a6b51a7412f61fd32f050953faadb11c"},
            {"name": "Vehicle_15_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_15_Experiment_A.csv",
             "sha256": "d5e5cdfd0878b9b9e158a9d78f94e2de32af7d1d1b4026aa1bfb6eaf9476d19b"},
            {"name": "Vehicle_16_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_16_Experiment_A.csv",
             "sha256": "e4a79cd27bf50f93540d536d2d64a81056711ec23b51072848e2aabda8336c30"},
            {"name": "Vehicle_17_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_17_Experiment_A.csv",
             "sha256": "948dd1ba9f1ca5582e32b1362d230ea86b6d669671be813de7147e7136c0e367"},
            {"name": "Vehicle_18_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_18_Experiment_A.csv",
             "sha256": "c43fd3bcd44ec6e1ab1136f4555e6bc9fc64eb5c3b2d018a8682f6388001c99b"},
            {"name": "Vehicle_19_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_19_Experiment_A.csv",
             "sha256": "6446ff9427cfcb240856c0aea7d405781bbae5ff12d2c2ce6a046a41b38d216e"},
            {"name": "Vehicle_20_Experiment_A.csv",
             "origin_path": "Stability Anbalysis/ARED Data - Experiment A/Vehicle_20_Experiment_A.csv",
             "sha256": "e4aecb30be53c447b334ac34f5dbe335ab14ca6b99f95a8893e308f354e3f3b7"},
        ],
    },
    "ngsim_i80_chains": {
        "title": "Human 6-car chains from NGSIM I-80 (EMD-smoothed, 25 s chains; the first 12 of 61 files)",
        "origin": {"repo": "Keke-Long/PERL_planning",
                   "commit": "53defbbe13e25360df7599a5687c3396dd9522e9",
                   "path": "data/NGSIM_I80/<file>"},
        "licence": "Apache-2.0 (the PERL_planning repository); the trajectories are US DOT's NGSIM I-80 data",
        "citation": "US DOT NGSIM I-80 (4:00-4:15 pm), EMD-smoothed reconstruction, cut into chains by "
                    "Keke-Long/PERL_planning; used in Long et al. (2024), Communications in Transportation "
                    "Research 4, 100154.",
        "files": [
            {"name": "1_11_24_44_55_54.csv",
             "origin_path": "data/NGSIM_I80/1_11_24_44_55_54.csv",
             "sha256": "36f5f9be3d573f28ecbeb1b3482554abf5bb982623a1447bff0095afb9b97ac8"},
            {"name": "11_24_44_55_54_59.csv",
             "origin_path": "data/NGSIM_I80/11_24_44_55_54_59.csv",
             "sha256": "eca28da0556c87921c2d1d0cd58e10d6edb436f2e0a3c94b75725f0863b77fdf"},
            {"name": "115_124_136_140_146_162.csv",
             "origin_path": "data/NGSIM_I80/115_124_136_140_146_162.csv",
             "sha256": "c0c99cac628d80948a3e718bdefde15d13c55a68bd007a43b2da0d2cd3057056"},
            {"name": "124_136_140_146_162_164.csv",
             "origin_path": "data/NGSIM_I80/124_136_140_146_162_164.csv",
             "sha256": "0bc6fde221835a513f66591df742b991718f04eba43e83530c9475578b958273"},
            {"name": "197_202_210_213_222_234.csv",
             "origin_path": "data/NGSIM_I80/197_202_210_213_222_234.csv",
             "sha256": "2bcdd436681f8fe4989d9581905a7edf74fe1e13494d9f3a7ed0f28ecaa8f7d5"},
            {"name": "202_210_213_222_234_252.csv",
             "origin_path": "data/NGSIM_I80/202_210_213_222_234_252.csv",
             "sha256": "d937546e41be01b21236f9bc85a523d12224c3e973449cfafebac16449b06138"},
            {"name": "210_213_222_234_252_253.csv",
             "origin_path": "data/NGSIM_I80/210_213_222_234_252_253.csv",
             "sha256": "74a733187de0089fb9068920780bfaa36e7529c12808f9ba28bdad8d199d2ffd"},
            {"name": "212_224_240_244_249_255.csv",
             "origin_path": "data/NGSIM_I80/212_224_240_244_249_255.csv",
             "sha256": "25f002ec153b173a43ade71d1cd5aede28367fc92d942c6eabdd95a55cc2f616"},
            {"name": "213_222_234_252_253_254.csv",
             "origin_path": "data/NGSIM_I80/213_222_234_252_253_254.csv",
             "sha256": "6752b7f9d5da7cff89f16be2a0311cfa59154018855d92bf0cd3739c69151e74"},
            {"name": "267_277_282_293_299_311.csv",
             "origin_path": "data/NGSIM_I80/267_277_282_293_299_311.csv",
             "sha256": "4d763bf0d52e5132ede30dd119e9c3070c150d465b3bd9b3c0e5c13b1980623d"},
            {"name": "277_282_293_299_311_329.csv",
             "origin_path": "data/NGSIM_I80/277_282_293_299_311_329.csv",
             "sha256": "4a2b0d54e2a614bba56e955c352b3c0c6c328e9ba7e2ccac6f6cdaea64b4d992"},
            {"name": "293_299_311_329_348_343.csv",
             "origin_path": "data/NGSIM_I80/293_299_311_329_348_343.csv",
             "sha256": "63f4e8eb0e031b4d656cca74a2edd720f5d04a55b86fa344008babdea9624385"},
        ],
    },
}

PRESENT, MISSING, CORRUPT = "present", "missing", "corrupt"


class FetchError(Exception):
    """A download that failed (HTTP error, no connection, hash mismatch, a folder that cannot be written); str()
    is one line naming the URL or the path and the reason. Nothing of the failed file was kept."""


def dataset_entry(dataset: str) -> dict:
    """The catalogue's entry for `dataset`; ConfigError listing the known names for any other."""
    try:
        return CATALOGUE[dataset]
    except KeyError:
        raise ConfigError(f"unknown dataset {dataset!r}; known: {', '.join(CATALOGUE)}") from None


def file_url(dataset: str, entry: dict, base_url: str | None = None) -> str:
    """Where `entry` (a file of `dataset`) is downloaded from: <base>/<repo>/<commit>/<url-quoted origin path>.
    `base_url` replaces the raw-content host (tests serve a local folder laid out the same way)."""
    origin = dataset_entry(dataset)["origin"]
    base = (base_url or BASE_URL).rstrip("/")
    return f"{base}/{origin['repo']}/{origin['commit']}/{quote(entry['origin_path'])}"


def data_dir(explicit: Path | None = None) -> Path:
    """The data directory: `explicit` (the --data-dir option), else $ACCPLAT_DATA, else the user cache folder
    (platformdirs: ~/.cache/accplat/data on Linux). An empty ACCPLAT_DATA counts as unset."""
    if explicit is not None:
        return Path(explicit)
    env = os.environ.get(ENV)
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("accplat")) / "data"


_data_dir = data_dir  # for the functions below whose `data_dir` argument hides the function's name


def content_sha256(path: Path | str) -> str:
    """The sha256 (hex) of a file's content: of the decompressed bytes for a `.gz` file, of the raw bytes
    otherwise, so a gzipped copy checks against the hash its origin publishes for the plain file. Streams in
    chunks. A `.gz` that is not valid gzip (or is cut short) raises ConfigError naming it; an unreadable file
    raises its OSError."""
    path = Path(path)
    digest = hashlib.sha256()
    try:
        with (gzip.open(path, "rb") if path.name.endswith(".gz") else open(path, "rb")) as f:
            while chunk := f.read(_CHUNK):
                digest.update(chunk)
    except (gzip.BadGzipFile, EOFError, zlib.error) as e:  # BadGzipFile is an OSError: caught before the rest
        raise ConfigError(f"{path}: not a valid gzip file ({e or type(e).__name__})") from None
    return digest.hexdigest()


def _matches(path: Path, sha256: str) -> bool:
    """Whether the content of `path` has hash `sha256`; a broken gzip file does not."""
    try:
        return content_sha256(path) == sha256
    except ConfigError:
        return False


def locate(dataset: str, name: str, data_dir: Path | None = None) -> Path | None:
    """The copy of a catalogued file in the data directory: <data_dir>/<dataset>/<name>, else the same + `.gz`,
    else None. The plain name is looked at first everywhere (status, fetch, resolve), so all agree on which
    copy counts when both exist."""
    folder = _data_dir(data_dir) / dataset
    for candidate in (folder / name, folder / f"{name}.gz"):
        if candidate.is_file():
            return candidate
    return None


def status(data_dir: Path | None = None) -> dict[str, list[dict]]:
    """Per dataset, per file: {"name", "state", "path"}, state present (content hash matches), missing, or
    corrupt (a copy whose content hash does not match, or a broken gzip); path the copy found, or None."""
    root = _data_dir(data_dir)
    report = {}
    for dataset, meta in CATALOGUE.items():
        rows = []
        for entry in meta["files"]:
            found = locate(dataset, entry["name"], root)
            state = MISSING if found is None else PRESENT if _matches(found, entry["sha256"]) else CORRUPT
            rows.append({"name": entry["name"], "state": state, "path": found})
        report[dataset] = rows
    return report


def catalogued(path: Path | str) -> tuple[str, dict] | None:
    """(dataset, file entry) when `path` is a catalogued file: its folder's name is a dataset's and its name (with
    `.gz` stripped) one of that dataset's files, wherever the folder is; None otherwise."""
    path = Path(path)
    name = path.name[:-3] if path.name.endswith(".gz") else path.name
    meta = CATALOGUE.get(path.parent.name)
    if meta is None:
        return None
    entry = next((f for f in meta["files"] if f["name"] == name), None)
    return None if entry is None else (path.parent.name, entry)


def check_catalogued(path: Path | str) -> None:
    """Raise ConfigError (one line: the file, the expected and the found sha256, the command that fetches a good
    copy) when `path` is a catalogued file whose content does not match the catalogue; nothing otherwise."""
    match = catalogued(path)
    if match is None:
        return
    dataset, entry = match
    try:
        found = content_sha256(path)
    except ConfigError as e:  # a broken gzip copy: its own words, then the same way out
        raise ConfigError(f"{e}; expected content sha256 {entry['sha256']}; "
                          f"fetch a good copy: accplat data fetch {dataset}") from None
    if found != entry["sha256"]:
        raise ConfigError(f"{path}: content sha256 {found}, expected {entry['sha256']} (the catalogue's "
                          f"{dataset}/{entry['name']}); fetch a good copy: accplat data fetch {dataset}")


def needs_data(dataset: str) -> str:
    """The one line that a command or a skipped test gives when `dataset` is not in the data directory."""
    return f"needs data: accplat data fetch {dataset} (or set {ENV} to a folder that holds {dataset}/)"


def resolve(path_text: str, data_dir: Path | None = None) -> Path:
    """A data file named by the user: the path itself when it exists as given, else <data_dir>/<path_text> or
    the same + `.gz` when that exists; else ConfigError naming both places tried (and, for a catalogued file,
    how to fetch it)."""
    given = Path(path_text)
    if given.exists():
        return given
    root = _data_dir(data_dir)
    for candidate in (root / path_text, root / f"{path_text}.gz"):
        if candidate.exists():
            return candidate
    match = catalogued(root / path_text)
    hint = f"; {needs_data(match[0])}" if match else ""
    raise ConfigError(f"{path_text}: not found as given ({given.absolute()}) nor in the data directory "
                      f"({root / path_text}[.gz]){hint}")


def _say(progress: bool, text: str, end: str = "\n") -> None:
    """A progress line (or part of one) on stderr, flushed so that it shows before a long download ends."""
    if progress:
        sys.stderr.write(text + end)
        sys.stderr.flush()


def _download_failure(error: Exception, url: str, sha256: str) -> FetchError:
    """The one-line FetchError for what pooch or requests raised while downloading `url`."""
    import requests

    if isinstance(error, requests.exceptions.HTTPError) and error.response is not None:
        reason = f"HTTP {error.response.status_code} {error.response.reason}"
    elif isinstance(error, requests.exceptions.Timeout):
        reason = f"no answer within {_TIMEOUT_S} s"
    elif isinstance(error, requests.exceptions.ConnectionError):
        reason = "could not connect"
    elif isinstance(error, ValueError):  # pooch's hash check of the downloaded temp file (which it deleted)
        got = re.search(r"but got ([0-9a-fA-F]+)", str(error))
        reason = (f"downloaded content has sha256 {got.group(1) if got else '?'}, the catalogue has {sha256}; "
                  "nothing was kept")
    else:
        reason = " ".join(str(error).split()) or type(error).__name__
    return FetchError(f"{url}: {reason}")


def fetch(dataset: str, data_dir: Path | None = None, base_url: str | None = None,
          progress: bool = True) -> list[tuple[Path, bool]]:
    """Download the files of `dataset` into <data_dir>/<dataset>/ from its pinned origin commit; returns
    (path, fetched) per file, fetched False for a copy already there whose content hash matches (a `.gz` copy
    too). Each download goes through pooch: a temp file in the same folder, its sha256 checked, then renamed to
    the final name (atomic); on a mismatch or an error the temp file is deleted. Files fetched before a failure
    stay (each is whole and checked); a dataset folder this call created and left empty is removed. Raises
    ConfigError for an unknown dataset, FetchError (one line: URL or path, reason) for anything else. Progress:
    one line per file on stderr when `progress`."""
    meta = dataset_entry(dataset)
    folder = _data_dir(data_dir) / dataset
    files = meta["files"]
    if folder.exists() and not folder.is_dir():
        raise FetchError(f"{folder}: exists and is not a directory")
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        from .errors import os_reason

        raise FetchError(f"{e.filename or folder}: {os_reason(e)}") from None
    import pooch

    # pooch logs every download at INFO on stderr; the lines below say the same once
    logger = pooch.get_logger()
    level = logger.level
    logger.setLevel("WARNING")
    done = []
    try:
        for i, entry in enumerate(files, 1):
            name, sha256 = entry["name"], entry["sha256"]
            found = locate(dataset, name, folder.parent)
            if found is not None and _matches(found, sha256):
                _say(progress, f"{name} ({i}/{len(files)}): present, content hash matches")
                done.append((found, False))
                continue
            url = file_url(dataset, entry, base_url)
            _say(progress, f"fetching {name} ({i}/{len(files)}) ...", end="")
            try:
                # progressbar would need tqdm; the line above is the progress
                path = pooch.retrieve(url, known_hash=f"sha256:{sha256}", fname=name, path=folder,
                                      progressbar=False,
                                      downloader=pooch.HTTPDownloader(timeout=_TIMEOUT_S, chunk_size=1 << 16))
            except OSError as e:  # requests' errors are OSErrors too: those first
                import requests

                _say(progress, " failed")
                if isinstance(e, requests.exceptions.RequestException):
                    raise _download_failure(e, url, sha256) from None
                from .errors import os_reason

                raise FetchError(f"{e.filename or folder / name}: {os_reason(e)}") from None
            except ValueError as e:
                _say(progress, " failed")
                raise _download_failure(e, url, sha256) from None
            _say(progress, " ok")
            done.append((Path(path), True))
    except BaseException:
        if created and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
        raise
    finally:
        logger.setLevel(level)
    return done
