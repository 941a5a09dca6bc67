"""``nocs-studio predict`` on an RGB-D folder: per-frame JSON, 2D box labels, and eval's 2D detection figures."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from nocs_studio.cli import main
from nocs_studio.evaluate.detection_2d import box_iou_2d, evaluate_2d
from nocs_studio.io.boxes_2d import BOXES_NAME, boxes_2d_document
from nocs_studio.io.dataset import open_nocs_dataset
from nocs_studio.io.detections_json import decode_rle, encode_rle, read_frame_detections
from nocs_studio.io.results import ImageResult, load_results_dir

FRAMES = 2


@pytest.fixture(scope="module")
def rgbd_folder(tmp_path_factory):
    """Two generated 320x240 frames as a plain RGB-D folder (color/, depth/, intrinsics.json), and their GT."""
    from nocs_studio.synth.sequence import generate_sequence

    root = tmp_path_factory.mktemp("seq")
    generate_sequence(root, frames=FRAMES, num_objects=4, scale=0.5, seed=3)
    dataset = open_nocs_dataset(root / "real" / "test" / "scene_1")
    folder = tmp_path_factory.mktemp("rgbd") / "capture"
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    truth = {}
    for i, record in enumerate(dataset.records):
        shutil.copy(record.files.color, folder / "color" / f"{i:06d}.png")
        shutil.copy(record.files.depth, folder / "depth" / f"{i:06d}.png")
        frame = dataset.load_frame(i)
        truth[f"{i:06d}"] = [(inst.class_id, inst.mask) for inst in frame.gt.objects() if inst.mask.any()]
    k = dataset.load_frame(0).intrinsics
    (folder / "intrinsics.json").write_text(json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
    return folder, truth


def _box_xyxy(mask):
    rows, cols = np.nonzero(mask)
    return [float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1)]


def test_rle_is_cocos_column_major_encoding():
    mask = np.array([[0, 1, 1], [1, 1, 0]], bool)  # column-major: 0 1 | 1 1 | 1 0
    rle = encode_rle(mask)
    assert rle == {"size": [2, 3], "counts": [1, 4, 1]}
    np.testing.assert_array_equal(decode_rle(rle), mask)
    starts_on = np.array([[1, 0], [1, 0]], bool)
    assert encode_rle(starts_on)["counts"] == [0, 2, 2]  # the first run counts background pixels
    np.testing.assert_array_equal(decode_rle(encode_rle(starts_on)), starts_on)


def test_predict_on_an_rgbd_folder_writes_the_documented_json_with_the_shipped_model(rgbd_folder, tmp_path, capsys):
    folder, truth = rgbd_folder
    out = tmp_path / "out"
    assert main(["predict", str(folder), "--out", str(out), "--device", "cpu", "--overlays"]) == 0  # no --model: shipped
    err = capsys.readouterr().err
    assert "no results pickles" in err and "detections of 2 frames" in err
    assert not list(out.glob("*.pkl"))
    files = sorted((out / "detections").iterdir())
    assert [f.name for f in files] == ["000000.json", "000001.json"]
    found = 0
    for path in files:
        doc = read_frame_detections(path)
        assert doc["frame"] == path.stem and doc["width"] == 320 and doc["height"] == 240
        assert doc["image"].endswith(f"color/{path.stem}.png") and doc["model"].endswith("nocs_cpu.pt")
        assert set(doc["intrinsics"]) == {"fx", "fy", "cx", "cy"}
        scores = [d["score"] for d in doc["detections"]]
        assert scores == sorted(scores, reverse=True)
        for det in doc["detections"]:
            assert set(det) == {"class", "class_id", "score", "box_xyxy", "mask", "mask_pixels", "fit", "pose", "size_m"}
            mask = decode_rle(det["mask"])
            assert mask.shape == (240, 320) and mask.sum() == det["mask_pixels"]
            if det["pose"] is None:
                assert not det["fit"]["ok"] and det["fit"]["reason"] and det["size_m"] is None
                continue
            pose = det["pose"]
            rt = np.array(pose["RT"])
            np.testing.assert_allclose(rt[:3, :3], pose["scale_m"] * np.array(pose["rotation"]), atol=1e-5)
            np.testing.assert_allclose(rt[:3, 3], pose["translation_m"], atol=1e-6)
            np.testing.assert_allclose(det["size_m"], pose["scale_m"] * np.array(pose["extents_nocs"]), atol=1e-5)
            # The shipped model on the engine's own frames: a confident detection lies on a GT object of its class.
            if det["score"] >= 0.5:
                best = max((float(box_iou_2d([_yxyx(det["box_xyxy"])], [_yxyx(_box_xyxy(m))])[0, 0]), c)
                           for c, m in truth[path.stem])
                found += best[0] >= 0.5 and best[1] == det["class_id"]
    assert found >= 3, found
    # The overlays draw the confident detections' 2D boxes in their class colour, the best on top.
    import cv2
    from nocs_studio.categories import CLASS_COLORS

    for path in files:
        image = cv2.cvtColor(cv2.imread(str(out / "overlays" / f"{path.stem}.jpg")), cv2.COLOR_BGR2RGB)
        assert image.shape == (240, 320, 3)
        best = read_frame_detections(path)["detections"][0]
        x1, y1, x2, y2 = (min(int(round(v)), hi) for v, hi in zip(best["box_xyxy"], (319, 239, 319, 239)))
        edges = [image[y2, x1 + 2:x2 - 2], image[y1 + 2:y2 - 2, x1], image[y1 + 2:y2 - 2, x2]]
        off = [np.median(np.abs(e.astype(int) - CLASS_COLORS[best["class_id"]]).max(axis=1)) for e in edges]
        assert min(off) < 60, off  # other labels may cover one edge, not all three


def _yxyx(xyxy):
    x1, y1, x2, y2 = xyxy
    return [y1, x1, y2, x2]


def test_boxes_json_labels_make_results_pickles_scored_in_2d(rgbd_folder, tmp_path, capsys):
    folder, truth = rgbd_folder
    labelled = tmp_path / "labelled"
    shutil.copytree(folder, labelled)
    # Frame 0 labelled with its GT boxes, frame 1 labelled as a negative (so its detections are false positives).
    labels = {"000000": [(int(c), _box_xyxy(m)) for c, m in truth["000000"]], "000001": []}
    (labelled / BOXES_NAME).write_text(json.dumps(boxes_2d_document(labels)))
    out = tmp_path / "out"
    assert main(["predict", str(labelled), "--out", str(out), "--device", "cpu"]) == 0
    assert "2 results pickles" in capsys.readouterr().err
    results = load_results_dir(out)
    assert len(results) == 2
    first = results[0]
    np.testing.assert_array_equal(first.gt_class_ids, [c for c, _ in labels["000000"]])
    want = [[int(np.floor(y1)), int(np.floor(x1)), int(np.ceil(y2)), int(np.ceil(x2))] for _, (x1, y1, x2, y2) in labels["000000"]]
    np.testing.assert_array_equal(first.gt_bboxes, want)
    assert not first.gt_poses_complete and len(results[1].gt_class_ids) == 0
    report = evaluate_2d(results)
    assert report.num_images == 2
    negatives = int(np.sum(results[1].pred_scores >= 0.5))  # frame 1 shows objects, labelled as none
    assert negatives > 0 and report.false_positives.sum() >= negatives  # each of its confident firings counts
    assert main(["eval", str(out), "--json", str(tmp_path / "e.json")]) == 0
    text = capsys.readouterr().out
    assert "2D detection: 2 images" in text and "2D-box-only ground truth left out" in text
    doc = json.loads((tmp_path / "e.json").read_text())
    assert doc["images_without_poses"] == 1 and doc["detection_2d"]["num_images"] == 2


def _result(gt_ids, gt_boxes, pred_ids, pred_boxes, scores):
    g, p = len(gt_ids), len(pred_ids)
    return ImageResult(
        source="", image_id=0, image_path="", gt_class_ids=np.array(gt_ids, np.int64),
        gt_rts=np.tile(np.eye(4), (g, 1, 1)), gt_scales=np.ones((g, 3)), gt_handle_visibility=np.ones(g, np.int64),
        gt_bboxes=np.array(gt_boxes, np.int64).reshape(-1, 4), pred_class_ids=np.array(pred_ids, np.int64),
        pred_bboxes=np.array(pred_boxes, np.int64).reshape(-1, 4), pred_scores=np.array(scores, float),
        pred_rts=np.tile(np.eye(4), (p, 1, 1)), pred_scales=np.ones((p, 3)),
    )


def test_2d_ap_recall_and_false_positives_have_the_known_values():
    mug_a, mug_b = [0, 0, 10, 10], [20, 20, 30, 30]
    image = _result([6, 6], [mug_a, mug_b],
                    [6, 6, 6, 2], [mug_a, [50, 50, 60, 60], [21, 21, 30, 30], mug_a],
                    [0.9, 0.8, 0.3, 0.7])                 # TP, FP, TP (IoU 0.81, below the score bar), wrong class
    negative = _result([], [], [6], [[0, 0, 5, 5]], [0.6])  # a firing on a frame with no object
    report = evaluate_2d([image, negative])
    mug = 5  # OBJECT_CLASS_IDS index of mug
    # Ranked mug detections: TP (P 1, R .5), FP, FP (negative frame), TP (P .5, R 1): AP = .5 * 1 + .5 * .5
    assert report.ap50[mug] == pytest.approx(75.0)
    assert report.recall[mug] == pytest.approx(0.5)      # only the 0.9 match is at score >= 0.5
    assert report.false_positives[mug] == 2 and report.false_positives[1] == 1  # the bowl on the mug
    assert report.false_positives_per_image == pytest.approx(1.5)
    assert np.isnan(report.ap50[1]) and report.mean_ap50 == pytest.approx(75.0)  # no bowl GT: not in the mean
    assert box_iou_2d([[21, 21, 30, 30]], [mug_b])[0, 0] == pytest.approx(81 / 100)


def test_a_bad_boxes_file_is_one_line_naming_it(rgbd_folder, tmp_path, capsys):
    folder, _ = rgbd_folder
    bad = tmp_path / "bad"
    shutil.copytree(folder, bad)
    (bad / BOXES_NAME).write_text(json.dumps(boxes_2d_document({"000000": [("teapot", [1, 2, 3, 4])]})))
    assert main(["predict", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "boxes.json" in err and "teapot" in err
    assert not (tmp_path / "o").exists()
