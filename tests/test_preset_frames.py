"""A preset's up axis is that of the data it is meant for: the frame the prepared manifest
records ("frame": up axis, units), or, for SHREC'16 (whose manifest records none), the
shipped partial model's, which was trained and scored on it."""
import json

import pytest

from canon import models as shipped
from canon.config import load_config, presets
from data_tools.prepare import main as prepare

#: preset -> the prepared source it is meant for (its header comment says which)
PRESET_DATA = {"cpu_small": "faust_r", "euc": "faust_r", "euc_comm": "faust_r",
               "paper_full": "faust_r", "marin_cpu": "faust_r", "faust_r_dn": "faust_r",
               "faust_r_dn_xyz": "faust_r", "people_partial_dn": "faust_r",
               "people_partial": "faust_r",
               "synthetic_cpu": "anny", "synthetic_dn": "anny", "synthetic_dn_xyz": "anny",
               "partial": "shrec16", "partial_cpu": "shrec16", "shrec16_partial_dn": "shrec16"}


def test_every_preset_says_what_data_it_is_for():
    assert set(presets()) <= set(PRESET_DATA), sorted(set(presets()) - set(PRESET_DATA))


@pytest.fixture(scope="module")
def faust_r_frame(faust_r_standin, tmp_path_factory):
    out = tmp_path_factory.mktemp("frame") / "data"
    prepare(["faust_r", "--root", str(faust_r_standin.root), "--out", str(out),
             "--geodesics", "none", "--no-progress", "--jobs", "1"])
    return json.loads((out / "manifest.json").read_text())["frame"]


def test_faust_r_presets_and_models_share_the_recorded_up_axis(faust_r_frame):
    assert faust_r_frame["up"] == "y"
    for name, source in PRESET_DATA.items():
        if source in ("faust_r", "anny"):   # anny records the same frame: y up, facing +z
            assert "xyz"[load_config(name).up_axis] == faust_r_frame["up"], name
    for name in ("faust_r", "faust_r_euc", "synthetic"):
        cfg = shipped.info(name)["config"]
        assert "xyz"[cfg["up_axis"]] == faust_r_frame["up"], name
        assert faust_r_frame["up"] + " up" in shipped.info(name)["facts"]["expects"], name


def test_shrec16_presets_are_z_up_as_the_partial_model():
    trained = shipped.info("shrec16_partial")["config"]["up_axis"]
    assert "xyz"[trained] == "z"
    for name, source in PRESET_DATA.items():
        if source == "shrec16":
            assert load_config(name).up_axis == trained, name
