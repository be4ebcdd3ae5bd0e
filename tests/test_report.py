"""results/report.html: self-contained, from the manifest, and as a person sees it in headless Chromium."""

import base64
import io
import json
import os
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from accplat import report
from accplat.cli import app

# distinct solid colours, one per synthetic figure, none of them a badge colour
COLOURS = [(230, 120, 20), (20, 160, 200), (150, 60, 200), (240, 220, 40)]
HOLDS = [True, False, None, True]


def png_of(rgb, size=(900, 600)) -> bytes:
    """A solid-colour PNG."""
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", size, rgb).save(buf, format="PNG")
    return buf.getvalue()


@pytest.fixture
def results(tmp_path):
    """A results dir with a manifest of four experiments, each with its own solid-colour figure."""
    res = tmp_path / "results"
    (res / "figures").mkdir(parents=True)
    entries = []
    for i, (rgb, holds) in enumerate(zip(COLOURS, HOLDS)):
        fig = res / "figures" / f"e{i}.png"
        fig.write_bytes(png_of(rgb))
        entries.append(dict(name=f"e{i}", title=f"experiment {i}", kind="single", hash=f"h{i}", table=str(res / "none"),
                            data_sha256=f"d{i}", recording=None, figure=str(fig), wall_s=1.5 + i, kernel_runs=10 * i,
                            claim=dict(claim=f"claim {i} | with a pipe", holds=holds, evidence=f"evidence {i}")))
    (res / "manifest.json").write_text(json.dumps({"experiments": entries}))
    return res, entries


def test_report_is_self_contained_and_holds_every_entry(results):
    res, entries = results
    out = report.write_report(res, screenshots=False)
    assert out == res / "report.html"
    page = out.read_text()
    assert not re.search(r"""(src|href)=["'](?!data:|#)""", page)  # nothing to fetch: data URIs and anchors only
    uris = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert [base64.b64decode(u) for u in uris] == [png_of(rgb) for rgb in COLOURS]  # every figure, in order
    for e in entries:
        for text in (e["name"], e["hash"], e["data_sha256"], e["claim"]["evidence"]):
            assert text in page
    assert page.count('class="badge"') == 2 * len(entries)  # summary + section
    assert "2 claims hold, 1 do not, 1 open" in page
    assert sorted(p.name for p in res.iterdir()) == ["figures", "manifest.json", "report.html"]  # no temp file


def test_readme_table_comes_from_the_entries(results):
    _, entries = results
    table = report.readme_table(entries)
    lines = table.splitlines()
    assert len(lines) == 2 + len(entries)
    assert lines[2] == "| e0 | claim 0 \\| with a pipe | holds | evidence 0 |"
    assert lines[3].split(" | ")[2] == "does not hold" and lines[4].split(" | ")[2] == "open"
    text = f"intro\n{report.README_BEGIN}\nstale\n{report.README_END}\nrest\n"
    new = report.replace_readme_block(text, entries)
    assert new.startswith("intro\n") and new.endswith("\nrest\n") and table in new
    assert report.replace_readme_block(new, entries) == new
    with pytest.raises(report.ReportError, match="markers"):
        report.replace_readme_block("no markers", entries)


def test_report_command_errors_are_one_line(tmp_path):
    r = CliRunner().invoke(app, ["--results-dir", str(tmp_path), "report"])
    assert r.exit_code == 2 and "manifest.json: no manifest" in r.output and "Traceback" not in r.output
    (tmp_path / "manifest.json").write_text("{not json")
    r = CliRunner().invoke(app, ["--results-dir", str(tmp_path), "report"])
    assert r.exit_code == 2 and "not an accplat manifest" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json"]


def close_to(img, rgb, tol=12):
    """Pixels within tol of an RGB colour."""
    return (np.abs(img - np.array(rgb)) <= tol).all(axis=2)


def bands(mask_rows):
    """Number of runs of consecutive True rows."""
    rows = np.asarray(mask_rows, dtype=np.int8)
    return int(((rows[1:] == 1) & (rows[:-1] == 0)).sum() + rows[0])


@pytest.mark.slow  # a browser
def test_chromium_shows_the_summary_and_every_figure(results, tmp_path):
    """Skipped where Chromium is missing, but a failure in CI (CI=true), which installs it."""
    from PIL import Image

    if report.chromium() is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("CI=true and Chromium is not installed (Debian package `chromium`)", pytrace=False)
        pytest.skip("Chromium not installed (Debian package `chromium`)")

    res, entries = results
    CliRunner().invoke(app, ["--results-dir", str(res), "report", "--no-screenshots"])
    shot = report.page_screenshot(res / "report.html", tmp_path / "page.png", size=(1400, 3600))
    img = np.asarray(Image.open(shot).convert("RGB")).astype(np.int16)
    # every figure painted at its displayed size (640 px wide, aspect 3:2), each below the previous one
    tops = []
    for rgb in COLOURS:
        mask = close_to(img, rgb)
        assert mask.sum() > 0.9 * report.FIGURE_WIDTH * report.FIGURE_WIDTH * 2 / 3, rgb
        tops.append(int(np.flatnonzero(mask.any(axis=1))[0]))
    assert tops == sorted(tops)
    # the summary above the first figure: one badge row per experiment, in the verdict's colour (plus the
    # first experiment's own badge, above its figure)
    top = img[: tops[0]]
    for holds in (True, False, None):
        colour = tuple(int(report.BADGE[holds][1][i:i + 2], 16) for i in (1, 3, 5))
        rows = close_to(top, colour, tol=6).sum(axis=1) > 30
        assert bands(rows) == HOLDS.count(holds) + (HOLDS[0] is holds), holds


def test_an_experiment_that_needs_data_is_listed_with_the_fetch_command(results):
    from accplat import experiments
    from accplat.config import NeedsData

    res, entries = results
    missing = experiments.needs_data_entry("ext18_short", NeedsData("needs data: accplat data fetch x", "x"))
    assert missing["title"].startswith("ext18 (short setting)")  # read from the file without resolving it
    (res / "manifest.json").write_text(json.dumps({"experiments": entries + [missing]}))
    page = report.write_report(res, screenshots=False).read_text()
    assert "ext18_short" in page and "needs data: accplat data fetch x" in page
    assert "2 claims hold, 1 do not, 2 open" in page
