"""The README's verdict table is the one `accplat report` renders from the data: they cannot disagree."""

from pathlib import Path

import pytest

from accplat import claims, config, experiments, report

README = Path(__file__).resolve().parents[2] / "README.md"


def test_readme_verdicts_match_the_shipped_experiments(figure_table):
    entries = []
    for name in experiments.reproduce_order(experiments.available()):  # the manifest's order
        try:
            table, meta, _ = figure_table(name)
        except config.NeedsData as e:  # the README states the verdicts on the measured data too
            pytest.skip(f"{name}: {e}")
        others = {ref: figure_table(ref)[:2] for ref in claims.REFERENCES.get(name, ())}  # as the manifest does
        entries.append(dict(name=name, claim=claims.verdict(name, config.from_dict(meta["config"]), table, meta,
                                                            others)))
    expected = report.readme_block(entries)
    assert report.readme_block_in(README.read_text(encoding="utf-8")) == expected, (
        "README verdicts are stale: run `accplat reproduce && accplat report --readme README.md`")
