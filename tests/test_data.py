"""The data directory and the catalogue (accplat.data, `accplat data ...`): no network, ever. Downloads come from a
loopback HTTP server serving a tmp folder laid out as <repo>/<commit>/<path>, for a small test catalogue."""

import gzip
import hashlib
import http.server
import json
import threading
from pathlib import Path

import pytest
from typer.testing import CliRunner

import realdata
from accplat import data
from accplat.cli import app
from accplat.config import ConfigError

REPO, COMMIT = "someone/tiny-data", "0123456789abcdef0123456789abcdef01234567"
CONTENT = {"a.csv": b"t,v\n0,1\n1,2\n", "b.csv": b"t,v\n0,3\n1,4\n" * 50, "c.csv": b"nothing serves this\n"}
ORIGIN = {"a.csv": "data/a.csv", "b.csv": "odd folder - spelt so/b.csv", "c.csv": "data/c.csv"}


def sha(content: bytes) -> str:
    return hashlib.sha256(content).hexdigest()


def entry(name):
    return {"name": name, "origin_path": ORIGIN[name], "sha256": sha(CONTENT[name])}


def meta(*names):
    return {"title": "test data", "origin": {"repo": REPO, "commit": COMMIT, "path": "data/<file>"},
            "licence": "none", "citation": "nobody", "files": [entry(n) for n in names]}


@pytest.fixture
def catalogue(monkeypatch):
    """A test catalogue: `tiny` (two files, one under a folder with spaces), `lost` (a file no server has)."""
    cat = {"tiny": meta("a.csv", "b.csv"), "lost": meta("c.csv")}
    monkeypatch.setattr(data, "CATALOGUE", cat)
    return cat


@pytest.fixture
def server(tmp_path, monkeypatch):
    """A loopback HTTP server on a free port serving tmp_path/"origin" (laid out as the raw-content host is), with
    the count of GET requests it answered. Proxies are turned off for it, so nothing leaves the machine."""
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    root = tmp_path / "origin"
    for name, content in CONTENT.items():
        if name != "c.csv":
            target = root / REPO / COMMIT / ORIGIN[name]
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(content)
    requests = []

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, directory=str(root), **kwargs)

        def do_GET(self):
            requests.append(self.path)
            super().do_GET()

        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.01}, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}", root, requests
    httpd.shutdown()
    httpd.server_close()


def invoke(*args):
    return CliRunner().invoke(app, ["data", *args])


def listing(folder: Path):
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else None


def one_error_line(r):
    """The one error line, last on stderr (after the progress lines)."""
    lines = r.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], r.stderr
    return errors[0]


# --- fetch ---------------------------------------------------------------------------------------------------


def test_fetch_writes_checks_and_skips_what_is_there(catalogue, server, tmp_path):
    base, _, requests = server
    dd = tmp_path / "data"
    r = invoke("fetch", "tiny", "--data-dir", str(dd), "--base-url", base)
    assert r.exit_code == 0, r.output
    assert listing(dd / "tiny") == ["a.csv", "b.csv"]
    for name in ("a.csv", "b.csv"):
        assert (dd / "tiny" / name).read_bytes() == CONTENT[name]
    # the origin path is URL-quoted (spaces) and taken from the pinned commit
    assert requests == [f"/{REPO}/{COMMIT}/data/a.csv", f"/{REPO}/{COMMIT}/odd%20folder%20-%20spelt%20so/b.csv"]
    assert "fetching a.csv (1/2) ... ok" in r.stderr and "fetching b.csv (2/2) ... ok" in r.stderr
    assert "2 fetched" in r.stdout

    again = invoke("fetch", "tiny", "--data-dir", str(dd), "--base-url", base)
    assert again.exit_code == 0, again.output
    assert len(requests) == 2 and "0 fetched, 2 already there" in again.stdout


def test_fetch_skips_a_gzipped_copy_and_replaces_a_corrupt_one(catalogue, server, tmp_path):
    base, _, requests = server
    folder = tmp_path / "data" / "tiny"
    folder.mkdir(parents=True)
    (folder / "a.csv.gz").write_bytes(gzip.compress(CONTENT["a.csv"]))
    (folder / "b.csv").write_bytes(b"damaged")
    done = data.fetch("tiny", tmp_path / "data", base_url=base, progress=False)
    assert [(p.name, new) for p, new in done] == [("a.csv.gz", False), ("b.csv", True)]
    assert len(requests) == 1 and (folder / "b.csv").read_bytes() == CONTENT["b.csv"]
    assert listing(folder) == ["a.csv.gz", "b.csv"]


def test_fetch_refuses_wrong_content_and_keeps_nothing(catalogue, server, tmp_path):
    base, origin, _ = server
    (origin / REPO / COMMIT / ORIGIN["b.csv"]).write_bytes(b"not what the catalogue says\n")
    dd = tmp_path / "data"
    r = invoke("fetch", "tiny", "--data-dir", str(dd), "--base-url", base)
    assert r.exit_code == 1
    line = one_error_line(r)
    assert f"{base}/{REPO}/{COMMIT}/odd%20folder%20-%20spelt%20so/b.csv" in line
    assert sha(b"not what the catalogue says\n") in line and catalogue["tiny"]["files"][1]["sha256"] in line
    # a.csv came first and is whole and checked; of b.csv nothing, under its name or a temp one
    assert listing(dd / "tiny") == ["a.csv"]


def test_fetch_of_a_missing_file_fails_and_leaves_no_folder(catalogue, server, tmp_path):
    base, _, _ = server
    dd = tmp_path / "data"
    r = invoke("fetch", "lost", "--data-dir", str(dd), "--base-url", base)
    assert r.exit_code == 1
    line = one_error_line(r)
    assert "HTTP 404" in line and f"{base}/{REPO}/{COMMIT}/data/c.csv" in line
    assert listing(dd) == []  # the folder this fetch created, empty, is gone


def test_fetch_refused_connection_names_the_url(catalogue, server, tmp_path):
    base, _, _ = server
    with pytest.raises(data.FetchError, match=r"^http://127\.0\.0\.1:1/.*/data/a\.csv: could not connect$"):
        data.fetch("tiny", tmp_path / "data", base_url="http://127.0.0.1:1", progress=False)
    assert listing(tmp_path / "data") == []


def test_fetch_into_an_unwritable_place_names_the_path(catalogue, server, tmp_path):
    base, _, requests = server
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "tiny").write_text("a file where the dataset's folder goes")
    r = invoke("fetch", "tiny", "--data-dir", str(tmp_path / "data"), "--base-url", base)
    assert r.exit_code == 1 and requests == []
    assert str(tmp_path / "data" / "tiny") in one_error_line(r)


def test_fetch_of_an_unknown_dataset_lists_the_known_ones(tmp_path):
    r = invoke("fetch", "nope", "--data-dir", str(tmp_path / "data"))
    assert r.exit_code == 2
    line = one_error_line(r)
    assert "'nope'" in line and all(name in line for name in ("openacc_zalazone", "ared_ring_expA",
                                                                "ngsim_i80_chains"))
    assert not (tmp_path / "data").exists()


def test_pooch_checks_a_temp_file_in_the_folder_before_the_final_name_exists(catalogue, server, tmp_path,
                                                                            monkeypatch):
    """What fetch relies on in pooch: the download goes to a temp file beside the final name, the hash is
    checked while the final name does not exist yet, then the temp file is renamed (same folder, so atomic)."""
    import pooch.core

    base, _, _ = server
    folder = tmp_path / "data" / "tiny"
    seen = []
    original = pooch.core.hash_matches

    def spy(fname, known_hash, strict=False, source=None):
        if strict:  # the check of a downloaded temp file
            seen.append((Path(fname), (folder / source).exists()))
        return original(fname, known_hash, strict=strict, source=source)

    monkeypatch.setattr(pooch.core, "hash_matches", spy)
    data.fetch("tiny", tmp_path / "data", base_url=base, progress=False)
    assert [(tmp.parent, tmp.name in ("a.csv", "b.csv"), final_existed) for tmp, final_existed in seen] == [
        (folder, False, False), (folder, False, False)]
    assert all(not tmp.exists() for tmp, _ in seen) and listing(folder) == ["a.csv", "b.csv"]


# --- hashes, status ------------------------------------------------------------------------------------------


def test_content_sha256_of_a_gzipped_copy_is_that_of_the_plain_file(tmp_path):
    plain, packed = tmp_path / "x.csv", tmp_path / "x.csv.gz"
    plain.write_bytes(CONTENT["b.csv"])
    packed.write_bytes(gzip.compress(CONTENT["b.csv"]))
    assert data.content_sha256(plain) == data.content_sha256(packed) == sha(CONTENT["b.csv"])
    assert data.content_sha256(packed) != sha(packed.read_bytes())


def test_content_sha256_of_a_broken_gzip_is_one_line(tmp_path):
    cut = tmp_path / "x.csv.gz"
    cut.write_bytes(gzip.compress(CONTENT["b.csv"])[:-12])  # cut short: no end marker
    with pytest.raises(ConfigError, match=r"x\.csv\.gz: not a valid gzip file"):
        data.content_sha256(cut)
    (tmp_path / "y.csv.gz").write_bytes(b"plain text")
    with pytest.raises(ConfigError, match="not a valid gzip file"):
        data.content_sha256(tmp_path / "y.csv.gz")


def test_status_present_missing_corrupt(monkeypatch, tmp_path):
    monkeypatch.setattr(data, "CATALOGUE", {"tiny": meta("a.csv", "b.csv"), "two": meta("a.csv", "b.csv"),
                                            "lost": meta("c.csv")})
    (tmp_path / "tiny").mkdir()
    (tmp_path / "tiny" / "a.csv").write_bytes(CONTENT["a.csv"])
    (tmp_path / "tiny" / "b.csv.gz").write_bytes(gzip.compress(CONTENT["b.csv"]))
    (tmp_path / "two").mkdir()
    (tmp_path / "two" / "a.csv").write_bytes(CONTENT["a.csv"] + b"2,3\n")
    (tmp_path / "two" / "b.csv.gz").write_bytes(b"not gzip")
    got = {ds: [(r["name"], r["state"], r["path"] and r["path"].name) for r in rows]
           for ds, rows in data.status(tmp_path).items()}
    assert got == {"tiny": [("a.csv", "present", "a.csv"), ("b.csv", "present", "b.csv.gz")],
                   "two": [("a.csv", "corrupt", "a.csv"), ("b.csv", "corrupt", "b.csv.gz")],
                   "lost": [("c.csv", "missing", None)]}


def test_list_json_on_an_empty_data_dir(catalogue, tmp_path):
    r = invoke("list", "--json", "--data-dir", str(tmp_path))
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["data_dir"] == str(tmp_path)
    assert [d["name"] for d in doc["datasets"]] == ["tiny", "lost"]
    assert {f["state"] for d in doc["datasets"] for f in d["files"]} == {"missing"}
    text = invoke("list", "--data-dir", str(tmp_path))
    assert text.exit_code == 0 and f"{REPO}@{COMMIT}" in text.stdout and "accplat data fetch tiny" in text.stdout


@pytest.fixture
def shared():
    where = realdata.root()
    if not where.is_dir():
        pytest.skip(f"no data directory at {where}: "
                    + "; ".join(data.needs_data(ds) for ds in ("openacc_zalazone", "ared_ring_expA",
                                                               "ngsim_i80_chains")))
    return where


def test_list_json_on_the_shared_copy_reports_every_file_present(shared):
    r = invoke("list", "--json", "--data-dir", str(shared))
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    states = {(d["name"], f["name"]): f["state"] for d in doc["datasets"] for f in d["files"]}
    assert len(states) == 38 and set(states.values()) == {"present"}


def test_catalogue_is_the_shared_copys_sha256sums(shared):
    sums = shared / "SHA256SUMS"
    if not sums.exists():
        pytest.skip(f"no {sums}")
    listed = {tuple(line.split()[1].split("/")): line.split()[0] for line in sums.read_text().splitlines()}
    assert listed == {(ds, f["name"]): f["sha256"] for ds, m in data.CATALOGUE.items() for f in m["files"]}


# --- the catalogue, the data directory, resolve, check_catalogued ----------------------------------------------


def test_catalogue_origins_and_urls():
    assert set(data.CATALOGUE) == {"openacc_zalazone", "ared_ring_expA", "ngsim_i80_chains"}
    for ds, m in data.CATALOGUE.items():
        assert {"title", "origin", "licence", "citation", "files"} <= set(m)
        assert len(m["origin"]["commit"]) == 40 and m["origin"]["repo"].count("/") == 1
        for f in m["files"]:
            assert len(f["sha256"]) == 64
    for f in data.CATALOGUE["openacc_zalazone"]["files"]:
        setting, name = f["name"].split("__")
        assert f["origin_path"] == f"data/OpenACC_data/{setting}/{name}"
    ared = data.CATALOGUE["ared_ring_expA"]["files"][2]
    assert ared["name"] == "Vehicle_3_Experiment_A.csv"
    assert data.file_url("ared_ring_expA", ared) == (
        "https://raw.githubusercontent.com/georgegunter/Car-Following-Stability-Analysis/"
        "e580e59f502c7133de6229c3a40e15ccf0884336/Stability%20Anbalysis/ARED%20Data%20-%20Experiment%20A/"
        "Vehicle_3_Experiment_A.csv")
    assert data.file_url("ared_ring_expA", ared, base_url="http://127.0.0.1:9/").startswith(
        "http://127.0.0.1:9/georgegunter/")


def test_data_dir_precedence(monkeypatch, tmp_path):
    import platformdirs

    monkeypatch.setattr(platformdirs, "user_cache_dir", lambda app: str(tmp_path / "cache" / app))
    monkeypatch.delenv(data.ENV, raising=False)
    assert data.data_dir() == tmp_path / "cache" / "accplat" / "data"
    monkeypatch.setenv(data.ENV, "")
    assert data.data_dir() == tmp_path / "cache" / "accplat" / "data"
    monkeypatch.setenv(data.ENV, str(tmp_path / "env"))
    assert data.data_dir() == tmp_path / "env"
    assert data.data_dir(tmp_path / "explicit") == tmp_path / "explicit"


def test_needs_data():
    assert data.needs_data("ared_ring_expA") == ("needs data: accplat data fetch ared_ring_expA "
                                                 "(or set ACCPLAT_DATA to a folder that holds ared_ring_expA/)")


def test_resolve(catalogue, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "here.csv").write_text("x")
    (tmp_path / "dd" / "tiny").mkdir(parents=True)
    (tmp_path / "dd" / "tiny" / "b.csv.gz").write_bytes(gzip.compress(CONTENT["b.csv"]))
    assert data.resolve("here.csv", tmp_path / "dd") == Path("here.csv")
    assert data.resolve("tiny/b.csv", tmp_path / "dd") == tmp_path / "dd" / "tiny" / "b.csv.gz"
    assert data.resolve("tiny/b.csv.gz", tmp_path / "dd") == tmp_path / "dd" / "tiny" / "b.csv.gz"
    with pytest.raises(ConfigError) as e:
        data.resolve("tiny/a.csv", tmp_path / "dd")
    msg = str(e.value)
    assert "\n" not in msg and str(tmp_path / "tiny" / "a.csv") in msg
    assert str(tmp_path / "dd" / "tiny" / "a.csv") in msg
    assert msg.endswith(data.needs_data("tiny"))
    with pytest.raises(ConfigError, match="not found") as e:
        data.resolve("other.csv", tmp_path / "dd")
    assert "needs data" not in str(e.value)


def test_check_catalogued(catalogue, tmp_path):
    folder = tmp_path / "anywhere" / "tiny"
    folder.mkdir(parents=True)
    good, bad = folder / "a.csv", folder / "b.csv.gz"
    good.write_bytes(CONTENT["a.csv"])
    bad.write_bytes(gzip.compress(b"changed\n"))
    assert data.catalogued(good) == ("tiny", catalogue["tiny"]["files"][0])
    assert data.catalogued(bad) == ("tiny", catalogue["tiny"]["files"][1])
    assert data.catalogued(tmp_path / "elsewhere" / "a.csv") is None
    assert data.catalogued(folder / "z.csv") is None
    data.check_catalogued(good)
    data.check_catalogued(tmp_path / "elsewhere.csv")  # not catalogued: not checked
    with pytest.raises(ConfigError) as e:
        data.check_catalogued(bad)
    msg = str(e.value)
    assert "\n" not in msg and str(bad) in msg and catalogue["tiny"]["files"][1]["sha256"] in msg
    assert sha(b"changed\n") in msg and "accplat data fetch tiny" in msg
    bad.write_bytes(b"not gzip")
    with pytest.raises(ConfigError, match=r"not a valid gzip file.*accplat data fetch tiny$"):
        data.check_catalogued(bad)


def test_without_the_data_reproduce_lists_the_experiments_on_it_and_builds_the_rest(monkeypatch, tmp_path):
    """A fresh clone without a data directory: `reproduce` goes on past an experiment on measured data, saying
    how to get the data, in its output, the manifest, `status`, `list` and the report; the others are built."""
    import json
    import shutil

    from typer.testing import CliRunner

    from accplat.cli import app
    from conftest import REPO

    folder = tmp_path / "experiments"
    folder.mkdir()
    shutil.copy(REPO / "experiments" / "ext18_short.toml", folder)
    (folder / "quick.toml").write_text('kind = "single"\n[model]\nvehicles = 2\n[numerics]\nduration = 5.0\n')
    monkeypatch.setenv("ACCPLAT_EXPERIMENTS", str(folder))
    monkeypatch.setenv(data.ENV, str(tmp_path / "no-data"))
    results = tmp_path / "results"
    got = CliRunner().invoke(app, ["--results-dir", str(results), "reproduce"])
    assert got.exit_code == 0, got.output
    line = "ext18_short: " + data.needs_data("openacc_zalazone")
    assert line in got.output and "quick: computed" in got.output
    entries = {e["name"]: e for e in json.loads((results / "manifest.json").read_text())["experiments"]}
    assert entries["ext18_short"]["needs_data"] == "openacc_zalazone" and entries["ext18_short"]["table"] is None
    assert entries["ext18_short"]["claim"]["evidence"] == data.needs_data("openacc_zalazone")
    assert entries["quick"]["table"] and not list(results.glob("ext18_short*"))
    status = CliRunner().invoke(app, ["--results-dir", str(results), "status"])
    assert "ext18_short  needs data needs data: accplat data fetch openacc_zalazone" in status.output
    listed = CliRunner().invoke(app, ["list"])
    assert listed.exit_code == 0 and "platoon_fit" in listed.output and "needs data" in listed.output
    report = CliRunner().invoke(app, ["--results-dir", str(results), "report", "--no-screenshots"])
    assert report.exit_code == 0, report.output
    assert data.needs_data("openacc_zalazone") in (results / "report.html").read_text()
    # an unknown dataset is a mistake, not missing data
    (folder / "ext18_short.toml").write_text((folder / "ext18_short.toml").read_text().replace(
        "data:openacc_zalazone/", "data:nosuchset/"))
    bad = CliRunner().invoke(app, ["--results-dir", str(results), "run", "ext18_short"])
    assert bad.exit_code == 2 and "unknown dataset 'nosuchset'" in bad.output
