"""data_tools.merge: one prepared folder made of several (links, renamed shapes, checks)."""
import json

import numpy as np
import pytest

from data_tools.cache import CacheError, PreparedDataset
from data_tools.merge import MergeError, main, merge
from data_tools.prepare import main as prepare


@pytest.fixture(scope="module")
def two_toys(tmp_path_factory):
    root = tmp_path_factory.mktemp("merge")
    a, b = root / "a", root / "b"
    prepare(["toy", "--out", str(a), "--count", "4", "--val-count", "2", "--test-count", "2",
             "--geodesics", "graph", "--no-progress", "--seed", "1"])
    prepare(["toy", "--out", str(b), "--count", "3", "--val-count", "1", "--test-count", "1",
             "--no-progress", "--seed", "2"])
    return a, b


def test_merged_folder_holds_both_inputs_under_new_names(two_toys, tmp_path):
    a, b = two_toys
    assert main([str(a), str(b), "--out", str(tmp_path / "m"), "--prefix", "", "b_"]) == 0
    m, A, B = PreparedDataset(tmp_path / "m"), PreparedDataset(a), PreparedDataset(b)
    assert m.names("train") == A.names("train") + ["b_" + n for n in B.names("train")]
    assert m.names("val") == A.names("val") + ["b_" + n for n in B.names("val")]
    # same arrays, checked against the inputs' hashes on load
    name = B.names("train")[1]
    np.testing.assert_array_equal(m.shape("b_" + name).points, B.shape(name).points)
    np.testing.assert_array_equal(m.shape("b_" + name).corr, B.shape(name).corr)
    assert not np.array_equal(m.shape("b_" + name).points, m.shape(name).points)
    # geodesics: linked for the input that has them only
    t = A.names("test")[0]
    assert m.has_geodesics(t) and not m.has_geodesics("b_" + B.names("test")[0])
    np.testing.assert_array_equal(m.geodesics(t), A.geodesics(t))
    man = json.loads((tmp_path / "m" / "manifest.json").read_text())
    assert [e["prefix"] for e in man["merged_from"]] == ["", "b_"]
    assert man["command"].startswith("python -m data_tools.merge ")


def test_default_prefix_and_name_clash(two_toys, tmp_path):
    a, b = two_toys
    m = merge([a, b], tmp_path / "m")
    assert f"b_{PreparedDataset(b).names('train')[0]}" in m.names("train")
    with pytest.raises(MergeError, match="already taken"):
        merge([a, a], tmp_path / "m2", prefixes=["", ""])
    with pytest.raises(MergeError, match="at least two"):
        merge([a], tmp_path / "m3")
    with pytest.raises(MergeError, match="one of the inputs"):
        merge([a, b], a)


def test_incompatible_inputs_are_refused(two_toys, tmp_path):
    a, b = two_toys
    c = tmp_path / "c"
    prepare(["toy", "--out", str(c), "--count", "2", "--val-count", "1", "--test-count", "1",
             "--no-progress"])
    man = json.loads((c / "manifest.json").read_text())
    man["pairing"] = "class"
    (c / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(MergeError, match="pairing 'class' differs"):
        merge([a, c], tmp_path / "m")
    assert main([str(a), str(c), "--out", str(tmp_path / "m")]) == 2


def test_a_changed_input_shape_fails_its_hash_check(two_toys, tmp_path):
    a, b = two_toys
    m = merge([a, b], tmp_path / "m")
    name = m.names("train")[0]
    target = (tmp_path / "m" / "shapes" / f"{name}.npz").resolve()
    other = (tmp_path / "m" / "shapes" / f"{m.names('train')[1]}.npz").resolve()
    (tmp_path / "m" / "shapes" / f"{name}.npz").unlink()
    (tmp_path / "m" / "shapes" / f"{name}.npz").symlink_to(other)  # the wrong file
    with pytest.raises(CacheError, match="hash mismatch"):
        PreparedDataset(tmp_path / "m").shape(name)
    assert target.is_file()
