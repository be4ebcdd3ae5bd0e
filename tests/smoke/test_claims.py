"""Every paper figure's claim, as the manifest reports it, on the shipped experiment's table."""

import pytest

from accplat import claims, config

from .conftest import claim

HOLDS = ["fig03", "fig04", "fig05", "fig06", "fig07", "fig09", "fig10", "fig11"]


@pytest.mark.parametrize("name", HOLDS)
def test_the_papers_claim_holds(figure_table, name):
    table, meta, _ = figure_table(name)
    verdict = claim(name, table, meta)
    assert verdict["holds"] is True, verdict["evidence"]


def test_fig08_claim_holds_against_fig07s_table(figure_table):
    """Fig. 8's claim compares two figures: computed from its table and Fig. 7's; open without Fig. 7's."""
    table, meta, _ = figure_table("fig08")
    t7, m7, _ = figure_table("fig07")
    verdict = claims.verdict("fig08", config.from_dict(meta["config"]), table, meta, {"fig07": (t7, m7)})
    assert verdict["holds"] is True, verdict["evidence"]
    assert claim("fig08", table, meta)["holds"] is None


def test_fig02_claim_holds_for_the_band_but_not_for_the_10th_vehicle_below_a_max(figure_table):
    """A finding (README): the collision band above the string line reproduces; "above the boundary the 10th
    vehicle stays below a_max" does not in every column, so the manifest reports the claim as not holding."""
    table, meta, _ = figure_table("fig02")
    verdict = claim("fig02", table, meta)
    assert verdict["holds"] is False
    assert "boundary above the line for every alpha >= 0.5: True" in verdict["evidence"]
