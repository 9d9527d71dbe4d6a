"""The partial-shape model ships like the full-shape ones: loadable by name and alias, weights
only, z up as SHREC'16."""
import canon
from canon import models as shipped


def test_partial_model_loads_by_name_and_alias_with_its_frame():
    assert "shrec16_partial" in shipped.names()
    assert shipped.resolve("partial") == "shrec16_partial"
    by_name, by_alias = canon.load_model("shrec16_partial"), canon.load_model("partial")
    source = canon.load_model(str(shipped.model_path("shrec16_partial")))
    for a, b, c in zip(by_name.state_dict().values(), by_alias.state_dict().values(),
                       source.state_dict().values()):
        assert (a == b).all() and (a == c).all()
    # SHREC'16 is z up and in arbitrary units: the card says so and the config records it
    assert by_name.config.up_axis == 2 and by_name.config.normalize == "unit"
    assert by_name.config.gam == 0.1 and by_name.config.lam == 1.0
    expects = shipped.info("shrec16_partial")["facts"]["expects"]
    assert "z up" in expects and "any units" in expects


def test_partial_card_reports_cuts_and_holes():
    meta = shipped.info("shrec16_partial")
    assert {"cuts", "holes"} <= set(meta["scores"][0])
    text = shipped.card("shrec16_partial")
    assert "cuts" in text and "holes" in text and meta["sha256"] in text
