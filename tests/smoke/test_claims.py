"""Every paper figure's claim, as the manifest reports it, on the shipped experiment's table."""

import pytest

from .conftest import claim

HOLDS = ["fig02", "fig03", "fig04", "fig05", "fig06", "fig07", "fig09", "fig10", "fig11"]


@pytest.mark.parametrize("name", HOLDS)
def test_the_papers_claim_holds(figure_table, name):
    table, meta, _ = figure_table(name)
    verdict = claim(name, table, meta)
    assert verdict["holds"] is True, verdict["evidence"]


def test_fig08_has_no_verdict_of_its_own_but_its_evidence(figure_table):
    """Fig. 8's claim compares two figures: the manifest gives the region sizes, not a verdict."""
    table, meta, _ = figure_table("fig08")
    verdict = claim("fig08", table, meta)
    assert verdict["holds"] is None and "0.75" in verdict["evidence"]
