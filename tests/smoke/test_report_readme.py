"""The README's verdict table is the one `accplat report` renders from the data: they cannot disagree."""

from pathlib import Path

from accplat import experiments, report

from .conftest import claim

README = Path(__file__).resolve().parents[2] / "README.md"


def test_readme_verdicts_match_the_shipped_experiments(figure_table):
    entries = []
    for name in experiments.reproduce_order(experiments.available()):  # the manifest's order
        table, meta, _ = figure_table(name)
        entries.append(dict(name=name, claim=claim(name, table, meta)))
    expected = report.readme_block(entries)
    assert report.readme_block_in(README.read_text(encoding="utf-8")) == expected, (
        "README verdicts are stale: run `accplat reproduce && accplat report --readme README.md`")
