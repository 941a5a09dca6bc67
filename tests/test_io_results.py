"""Results pickles: validation with one clear error per problem, and the public write format."""

from __future__ import annotations

import pickle
import pickletools

import numpy as np
import pytest

from nocs_studio.errors import DataError
from nocs_studio.io.results import (
    ImageResult,
    load_result,
    load_results_dir,
    result_from_dict,
    result_to_dict,
    write_result,
)


def _pose(t: tuple[float, float, float], scale: float = 0.2) -> np.ndarray:
    rt = np.eye(4)
    rt[:3, :3] *= scale
    rt[:3, 3] = t
    return rt


def result_dict(n_gt: int = 2, n_pred: int = 3) -> dict:
    """A valid public-format results dict with G = n_gt, P = n_pred."""
    return {
        "image_id": 7,
        "image_path": "data/real/test/scene_1/0000",
        "gt_class_ids": np.arange(1, n_gt + 1, dtype=np.int32),
        "gt_bboxes": np.array([[10, 20, 30, 40]] * n_gt, dtype=np.int32),
        "gt_RTs": np.array([_pose((0.1 * i, 0.0, 1.0)) for i in range(n_gt)]).reshape(-1, 4, 4),
        "gt_scales": np.full((n_gt, 3), 0.5),
        "gt_handle_visibility": np.ones(n_gt, dtype=np.int32),
        "pred_class_ids": np.arange(1, n_pred + 1, dtype=np.int32),
        "pred_bboxes": np.array([[1, 2, 3, 4]] * n_pred, dtype=np.int32),
        "pred_scores": np.linspace(0.9, 0.5, n_pred).astype(np.float32),
        "pred_RTs": np.array([_pose((0.0, 0.1 * i, 1.0)) for i in range(n_pred)]).reshape(-1, 4, 4),
        "pred_scales": np.full((n_pred, 3), 0.4),
    }


def _write(path, data) -> None:
    path.write_bytes(pickle.dumps(data, protocol=4))


def test_valid_file_loads_with_its_values(tmp_path):
    path = tmp_path / "results_0007.pkl"
    data = result_dict()
    _write(path, data)
    result = load_result(path)
    assert isinstance(result, ImageResult)
    assert result.source == str(path)
    assert result.image_id == 7 and result.image_path == "data/real/test/scene_1/0000"
    np.testing.assert_array_equal(result.gt_class_ids, [1, 2])
    np.testing.assert_array_equal(result.pred_rts, data["pred_RTs"])
    np.testing.assert_allclose(result.pred_scores, [0.9, 0.7, 0.5], rtol=1e-6)
    assert result.gt_rts.shape == (2, 4, 4) and result.pred_scales.shape == (3, 3)


def test_defaults_for_missing_optional_fields(tmp_path):
    data = result_dict()
    del data["gt_handle_visibility"], data["gt_bboxes"], data["image_id"], data["image_path"]
    path = tmp_path / "results_val_00000_0003.pkl"
    _write(path, data)
    result = load_result(path)
    np.testing.assert_array_equal(result.gt_handle_visibility, [1, 1])
    np.testing.assert_array_equal(result.gt_bboxes, np.zeros((2, 4)))
    assert result.image_id == "val_00000_0003"
    assert result.image_path == ""


def test_empty_detections_with_any_empty_shape(tmp_path):
    data = result_dict(n_gt=1, n_pred=0)
    for name in ("pred_class_ids", "pred_bboxes", "pred_scores", "pred_RTs", "pred_scales"):
        data[name] = np.array([])  # how "no detections" often looks in the public files
    path = tmp_path / "results_a.pkl"
    _write(path, data)
    result = load_result(path)
    assert result.pred_rts.shape == (0, 4, 4)
    assert result.pred_bboxes.shape == (0, 4)
    assert result.pred_scores.shape == (0,)


def _broken(field: str, value) -> dict:
    data = result_dict()
    if value is _MISSING:
        del data[field]
    else:
        data[field] = value
    return data


_MISSING = object()
_BAD_LAST_ROW = result_dict()["pred_RTs"].copy()
_BAD_LAST_ROW[1, 3] = [0, 0, 1e-12, 1]
_REFLECTED = result_dict()["pred_RTs"].copy()
_REFLECTED[2, :3, :3] = -_REFLECTED[2, :3, :3]
_NAN_SCALES = np.full((2, 3), 0.5)
_NAN_SCALES[1, 2] = np.nan

BAD_FIELDS = [
    ("gt_RTs", _MISSING, "missing field"),
    ("pred_scores", _MISSING, "missing field"),
    ("pred_RTs", np.zeros((3, 3, 4)), r"expected shape \(n, 4, 4\), got \(3, 3, 4\)"),
    ("pred_RTs", _BAD_LAST_ROW, r"pose 1 has last row \[0, 0, 1e-12, 1\], expected exactly \[0, 0, 0, 1\]"),
    ("pred_RTs", _REFLECTED, r"pose 2 has a rotation block with determinant -[0-9.e-]+ \(expected s \* R"),
    ("gt_scales", _NAN_SCALES, "contains NaN"),
    ("pred_scores", np.array([0.5, np.inf, 0.2]), "contains infinite"),
    ("pred_scales", np.full((2, 3), 0.4), "has 2 entries, expected 3"),
    ("gt_handle_visibility", np.ones(5), "has 5 entries, expected 2"),
    ("gt_class_ids", np.array([1, 7]), "class id 7 outside 0..6"),
    ("pred_class_ids", np.array([1.0, 2.5, 3.0]), "non-integral"),
    ("pred_bboxes", np.zeros((3, 5), np.int32), r"expected shape \(n, 4\)"),
    ("gt_RTs", "not an array", "expected a numeric array"),
]


@pytest.mark.parametrize(("field", "value", "problem"), BAD_FIELDS)
def test_each_bad_field_names_file_and_field(tmp_path, field, value, problem):
    path = tmp_path / "results_bad.pkl"
    _write(path, _broken(field, value))
    with pytest.raises(DataError, match=problem) as info:
        load_result(path)
    assert info.value.field == field
    assert str(info.value).startswith(f"{path}: {field}: ")


def test_not_a_dict(tmp_path):
    path = tmp_path / "results_list.pkl"
    _write(path, [1, 2, 3])
    with pytest.raises(DataError, match="expected a dict of fields, got list"):
        load_result(path)


def test_results_dir_sorted_and_errors(tmp_path):
    for name, image_id in (("results_b.pkl", 2), ("results_a.pkl", 1), ("results_c.pkl", 3)):
        data = result_dict()
        data["image_id"] = image_id
        _write(tmp_path / name, data)
    (tmp_path / "other.pkl").write_bytes(b"ignored: not results_*.pkl")
    results = load_results_dir(tmp_path)
    assert [r.image_id for r in results] == [1, 2, 3]
    with pytest.raises(DataError, match="results folder not found"):
        load_results_dir(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match=r"no results_\*\.pkl files"):
        load_results_dir(empty)
    (tmp_path / "results_d.pkl").write_bytes(b"\x80\x04\x95")  # truncated
    with pytest.raises(DataError, match="results_d.pkl: corrupt or truncated pickle"):
        load_results_dir(tmp_path)


def test_write_round_trip_and_public_format(tmp_path):
    original = load_result_from(tmp_path, result_dict())
    out = tmp_path / "out" / "results_0007.pkl"
    write_result(out, original)
    again = load_result(out)
    for name in ("gt_class_ids", "gt_rts", "gt_scales", "gt_handle_visibility", "gt_bboxes",
                 "pred_class_ids", "pred_bboxes", "pred_rts", "pred_scales"):
        np.testing.assert_array_equal(getattr(again, name), getattr(original, name), err_msg=name)
    np.testing.assert_allclose(again.pred_scores, original.pred_scores)
    raw = pickle.loads(out.read_bytes())
    assert raw["pred_bboxes"].dtype == np.int32
    assert raw["pred_class_ids"].dtype == np.int32
    assert set(raw) == {"image_id", "image_path", "gt_class_ids", "gt_bboxes", "gt_RTs", "gt_scales",
                        "gt_handle_visibility", "pred_class_ids", "pred_bboxes", "pred_scores",
                        "pred_RTs", "pred_scales"}
    # numpy 1.x cannot import numpy._core: the file must name numpy.core only.
    globals_ = [arg for op, arg, _ in pickletools.genops(out.read_bytes()) if op.name == "GLOBAL"]
    assert "numpy.core.multiarray _reconstruct" in globals_
    assert not any(str(g).startswith("numpy._core") for g in globals_)


def load_result_from(tmp_path, data) -> ImageResult:
    path = tmp_path / "results_src.pkl"
    _write(path, data)
    return load_result(path)


def test_write_fixes_degenerate_boxes_and_last_row(tmp_path):
    data = result_dict(n_gt=1, n_pred=3)
    data["pred_bboxes"] = np.array([[0, 0, 0, 0], [5, 6, 5, 6], [1, 2, 9, 9]], dtype=np.int32)
    result = result_from_dict(data)
    rts = result.pred_rts.copy()
    rts[0, 3] = [1e-17, 0, 0, 1 - 1e-16]  # rounding noise from a matrix product
    result = ImageResult(**{**result.__dict__, "pred_rts": rts})
    out = result_to_dict(result)
    assert out["pred_bboxes"].tolist() == [[0, 0, 1, 1], [5, 6, 6, 7], [1, 2, 9, 9]]
    assert not np.any(np.all(out["pred_bboxes"] == 0, axis=1))
    np.testing.assert_array_equal(out["pred_RTs"][:, 3], [[0, 0, 0, 1]] * 3)
    not_a_pose = rts.copy()
    not_a_pose[0, 3] = [0, 0, 0.5, 1]  # refuse rather than "fix"
    with pytest.raises(ValueError, match="last row"):
        result_to_dict(ImageResult(**{**result.__dict__, "pred_rts": not_a_pose}))
    with pytest.raises(ValueError, match="pred_scores"):
        result_to_dict(ImageResult(**{**result.__dict__, "pred_scores": np.array([0.1, np.nan, 0.3])}))
