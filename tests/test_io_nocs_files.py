"""Per-frame NOCS file codecs: exact round trips, the documented encodings, clear errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nocs_studio.errors import DataError
from nocs_studio.io.nocs_files import (
    MetaLine,
    read_color,
    read_composed_depth,
    read_coord,
    read_depth,
    read_mask,
    read_meta,
    write_color,
    write_composed_depth,
    write_coord,
    write_depth,
    write_mask,
    write_meta,
)

H, W = 6, 8


def test_color_round_trip_is_exact_and_stored_bgr(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    path = tmp_path / "0000_color.png"
    write_color(path, rgb)
    np.testing.assert_array_equal(read_color(path), rgb)
    # On disk the channels are in OpenCV's BGR order, as in the public data.
    np.testing.assert_array_equal(cv2.imread(str(path)), rgb[:, :, ::-1])


def test_color_accepts_grey_and_bgra(tmp_path):
    grey = np.arange(H * W, dtype=np.uint8).reshape(H, W)
    cv2.imwrite(str(tmp_path / "g.png"), grey)
    np.testing.assert_array_equal(read_color(tmp_path / "g.png"), np.stack([grey] * 3, axis=2))
    bgra = np.zeros((H, W, 4), np.uint8)
    bgra[..., 0], bgra[..., 1], bgra[..., 2], bgra[..., 3] = 10, 20, 30, 40
    cv2.imwrite(str(tmp_path / "a.png"), bgra)
    assert read_color(tmp_path / "a.png")[0, 0].tolist() == [30, 20, 10]


def test_depth_round_trip_in_millimetres(tmp_path):
    depth = np.array([[0.0, 0.5, 1.2345, 65.535], [np.nan, -1.0, 0.0004, 2.0]], dtype=np.float32)
    path = tmp_path / "0000_depth.png"
    write_depth(path, depth)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    # Rounded to whole mm; NaN / negative -> 0 (none); a tiny positive depth keeps 1 mm.
    assert raw.tolist() == [[0, 500, 1235, 65535], [0, 0, 1, 2000]]
    back = read_depth(path)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, (raw / 1000.0).astype(np.float32))


def test_depth_beyond_uint16_is_refused(tmp_path):
    with pytest.raises(ValueError, match="65.535"):
        write_depth(tmp_path / "d.png", np.full((2, 2), 70.0))


def test_legacy_three_channel_depth_is_g_times_256_plus_r(tmp_path):
    bgr = np.zeros((2, 3, 3), dtype=np.uint8)
    bgr[0, 0] = (7, 3, 232)  # B is ignored; G = 3, R = 232 -> 3 * 256 + 232 = 1000 mm
    bgr[0, 1] = (0, 255, 255)  # 65535 mm: would wrap if multiplied as uint8
    bgr[1, 2] = (0, 1, 0)  # 256 mm
    path = tmp_path / "legacy_depth.png"
    cv2.imwrite(str(path), bgr)
    np.testing.assert_allclose(read_depth(path), [[1.0, 65.535, 0], [0, 0, 0.256]], atol=1e-6)


def test_composed_depth_no_depth_code(tmp_path):
    depth = np.array([[0.0, 1.5], [np.inf, 32.0]])
    path = tmp_path / "0000_composed.png"
    write_composed_depth(path, depth)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.tolist() == [[32001, 1500], [32001, 32000]]
    np.testing.assert_allclose(read_composed_depth(path), [[0.0, 1.5], [0.0, 32.0]], atol=1e-6)
    with pytest.raises(ValueError):
        write_composed_depth(path, np.full((1, 1), 32.001))


def test_mask_round_trip_and_third_channel_of_colour_masks(tmp_path):
    ids = np.full((H, W), 255, dtype=np.uint8)
    ids[1:3, 2:5] = 1
    ids[4, :] = 7
    path = tmp_path / "0000_mask.png"
    write_mask(path, ids)
    np.testing.assert_array_equal(read_mask(path), ids)
    # Public masks may be 3-channel: the id is the third channel of an OpenCV (BGR) read.
    three = np.zeros((H, W, 3), dtype=np.uint8)
    three[..., 2] = ids
    three[..., 0] = 99
    cv2.imwrite(str(tmp_path / "m3.png"), three)
    np.testing.assert_array_equal(read_mask(tmp_path / "m3.png"), ids)


def test_coord_quantisation_and_z_flip(tmp_path):
    nocs = np.zeros((2, 3, 3))
    nocs[0, 0] = (0.5, 0.25, 0.0)
    nocs[0, 1] = (1.0, 0.0, 1.0)
    nocs[0, 2] = (0.1, 0.9, 0.5)
    mask = np.zeros((2, 3), dtype=bool)
    mask[0] = True
    nocs[1, 0] = (0.7, 0.7, 0.7)  # outside the mask: stored as 0
    path = tmp_path / "0000_coord.png"
    write_coord(path, nocs, mask)
    bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    rgb = bgr[:, :, ::-1].astype(int)
    # R = round(255 x), G = round(255 y), B = round(255 (1 - z)), halves rounded up.
    assert rgb[0, 0].tolist() == [128, 64, 255]  # 127.5 -> 128, 63.75 -> 64, z = 0 -> 255
    assert rgb[0, 1].tolist() == [255, 0, 0]
    assert rgb[0, 2].tolist() == [26, 230, 128]  # 25.5 -> 26, 229.5 -> 230, 127.5 -> 128
    assert rgb[1].tolist() == [[0, 0, 0]] * 3
    back = read_coord(path)
    assert back.dtype == np.float32
    np.testing.assert_allclose(back[0, 0], [128 / 255, 64 / 255, 0.0], atol=1e-7)
    np.testing.assert_allclose(back[0, 2], [26 / 255, 230 / 255, 1 - 128 / 255], atol=1e-7)
    # Every stored value is within half a step (1/510) of the original.
    assert np.max(np.abs(back[mask] - nocs[mask])) <= 0.5 / 255 + 1e-7


def test_coord_random_round_trip_error_bound(tmp_path):
    rng = np.random.default_rng(1)
    nocs = rng.uniform(0, 1, (H, W, 3))
    mask = np.ones((H, W), dtype=bool)
    write_coord(tmp_path / "c.png", nocs, mask)
    err = np.abs(read_coord(tmp_path / "c.png") - nocs)
    assert err.max() <= 0.5 / 255 + 1e-6


def test_meta_camera_and_real_columns(tmp_path):
    path = tmp_path / "0000_meta.txt"
    path.write_text("1 6 03797390 a1b2c3\n\n2 0 02876657 d4e5\n")
    assert read_meta(path) == [
        MetaLine(1, 6, "a1b2c3", "03797390"),
        MetaLine(2, 0, "d4e5", "02876657"),
    ]
    assert read_meta(path)[0].model_key == "03797390/a1b2c3"
    real = tmp_path / "real_meta.txt"
    real.write_text("1 1 bottle_red_stanford_norm\n2 2 bowl_blue_ikea_norm\n")
    lines = read_meta(real)
    assert lines == [MetaLine(1, 1, "bottle_red_stanford_norm"), MetaLine(2, 2, "bowl_blue_ikea_norm")]
    assert lines[0].model_key == "bottle_red_stanford_norm"
    out = tmp_path / "written_meta.txt"
    write_meta(out, lines + [MetaLine(3, 6, "m", "03797390")])
    assert out.read_text() == "1 1 bottle_red_stanford_norm\n2 2 bowl_blue_ikea_norm\n3 6 03797390 m\n"


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("1 6\n", "columns"),
        ("x 6 name\n", "instance id 'x' is not an integer"),
        ("1 9 name\n", "class id 9 outside 0..6"),
        ("1 1 a\n1 2 b\n", "appears twice"),
    ],
)
def test_bad_meta_names_file_and_line(tmp_path, text, problem):
    path = tmp_path / "0000_meta.txt"
    path.write_text(text)
    with pytest.raises(DataError, match=problem) as info:
        read_meta(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("reader", [read_color, read_depth, read_composed_depth, read_mask, read_coord])
def test_missing_corrupt_and_truncated_images(tmp_path, reader, capfd):
    with pytest.raises(DataError, match="file not found"):
        reader(tmp_path / "missing.png")
    good = tmp_path / "good.png"
    write_color(good, np.zeros((H, W, 3), np.uint8))
    truncated = tmp_path / "truncated.png"
    truncated.write_bytes(good.read_bytes()[:40])
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"not a png at all" * 10)
    for path in (truncated, empty, garbage):
        with pytest.raises(DataError, match="not a readable image") as info:
            reader(path)
        assert str(path) in str(info.value)
    assert "libpng" not in capfd.readouterr().err  # OpenCV's decoder logging is silenced


def test_wrong_dtype_and_channels(tmp_path):
    path16 = tmp_path / "rgb16.png"
    cv2.imwrite(str(path16), np.zeros((H, W, 3), np.uint16))
    with pytest.raises(DataError, match="8-bit"):
        read_color(path16)
    with pytest.raises(DataError, match="mask must be 8-bit"):
        read_mask(path16)
    grey8 = tmp_path / "grey8.png"
    cv2.imwrite(str(grey8), np.zeros((H, W), np.uint8))
    with pytest.raises(DataError, match="depth must be a uint16"):
        read_depth(grey8)
    with pytest.raises(DataError, match="3 channels"):
        read_coord(grey8)


def test_writers_reject_bad_arrays(tmp_path):
    with pytest.raises(ValueError):
        write_color(tmp_path / "c.png", np.zeros((H, W), np.uint8))
    with pytest.raises(ValueError):
        write_mask(tmp_path / "m.png", np.full((H, W), 300))
    with pytest.raises(ValueError):
        write_coord(tmp_path / "n.png", np.full((H, W, 3), np.nan), np.ones((H, W), bool))
    assert not list(tmp_path.iterdir())  # nothing half-written
