"""COCO instances as a masks-only training source: RLE / polygon masks, class mapping, errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from nocs_studio.categories import CLASS_IDS
from nocs_studio.errors import DataError
from nocs_studio.io.coco import annotation_mask, decode_rle, open_coco_dataset
from nocs_studio.train.config import SourceSpec, train_config
from nocs_studio.train.data import MixedSources


def test_uncompressed_rle_is_column_major_starting_with_background():
    mask = decode_rle([0, 2, 98], 10, 10)
    assert mask.sum() == 2 and mask[0, 0] and mask[1, 0] and not mask[0, 1]


def test_compressed_rle_strings_decode_to_known_counts():
    # '2','3','4' are the counts themselves; 'N' is 30 = -2 with the sign bit: the 4th count is stored
    # relative to the 2nd (1 = 3 - 2); 'T3' is 100 in two 5-bit groups (4 + 3 * 32).
    assert decode_rle("234N", 10, 1).tolist() == decode_rle([2, 3, 4, 1], 10, 1).tolist()
    assert decode_rle([2, 3, 4, 1], 10, 1)[:, 0].tolist() == [False] * 2 + [True] * 3 + [False] * 4 + [True]
    assert decode_rle("T3", 10, 10).sum() == 0
    with pytest.raises(ValueError):
        decode_rle([50, 60], 10, 10)


def test_polygon_fills_the_rectangle_it_outlines():
    mask = annotation_mask([[2, 3, 7, 3, 7, 8, 2, 8]], 12, 12)
    assert mask[3:9, 2:8].all() and mask.sum() == 36


def _coco_folder(tmp_path):
    root = tmp_path / "coco"
    (root / "annotations").mkdir(parents=True)
    (root / "val2017").mkdir()
    image = np.zeros((40, 60, 3), np.uint8)
    image[10:30, 20:40] = (200, 50, 50)
    cv2.imwrite(str(root / "val2017" / "000000000001.jpg"), image)
    cv2.imwrite(str(root / "val2017" / "000000000002.jpg"), image)
    data = {
        "images": [{"id": 1, "file_name": "000000000001.jpg", "height": 40, "width": 60},
                   {"id": 2, "file_name": "000000000002.jpg", "height": 40, "width": 60}],
        "categories": [{"id": 1, "name": "person"}, {"id": 47, "name": "cup"}, {"id": 73, "name": "laptop"}],
        "annotations": [
            {"id": 10, "image_id": 1, "category_id": 47, "iscrowd": 0,
             "segmentation": [[20, 10, 39, 10, 39, 29, 20, 29]]},
            {"id": 11, "image_id": 1, "category_id": 73, "iscrowd": 0,
             "segmentation": {"counts": [0, 40, 2360], "size": [40, 60]}},
            {"id": 12, "image_id": 1, "category_id": 47, "iscrowd": 1,
             "segmentation": {"counts": [0, 100, 2300], "size": [40, 60]}},
            {"id": 13, "image_id": 2, "category_id": 1, "iscrowd": 0, "segmentation": [[0, 0, 5, 0, 5, 5]]},
        ],
    }
    path = root / "annotations" / "instances_val2017.json"
    path.write_text(json.dumps(data))
    return path


def test_coco_file_gives_the_images_with_nocs_classes_and_their_masks(tmp_path):
    dataset = open_coco_dataset(_coco_folder(tmp_path))
    assert len(dataset) == 1  # image 2 shows only a person
    frame = dataset[0]
    assert frame.rgb.shape == (40, 60, 3) and not frame.depth_m.any()
    classes = [inst.class_id for inst in frame.gt.objects()]
    assert classes == [CLASS_IDS["mug"], CLASS_IDS["laptop"]]  # the crowd cup is not a target
    mug, laptop = frame.gt.objects()
    assert mug.mask[10:30, 20:40].all() and mug.mask.sum() == 400 and mug.nocs is None
    assert laptop.mask[:, 0].all() and laptop.mask.sum() == 40  # the first column


def test_coco_source_trains_masks_without_nocs_targets(tmp_path, tiny_camera_dataset):
    config = train_config("cpu", sources=(SourceSpec(str(tiny_camera_dataset)),
                                          SourceSpec(str(_coco_folder(tmp_path)), kind="coco", nocs=False)))
    data = MixedSources(config, augment=False)
    coco_index = next(i for i in range(200) if data.locate(i)[0] == 1)
    _, target = data[coco_index]
    assert "nocs" not in target and target["labels"].tolist() == [CLASS_IDS["mug"], CLASS_IDS["laptop"]]


def test_bad_coco_files_name_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DataError, match="bad.json: not a valid JSON"):
        open_coco_dataset(bad)
    bad.write_text(json.dumps({"images": []}))
    with pytest.raises(DataError, match="not a COCO instances file"):
        open_coco_dataset(bad)
    path = _coco_folder(tmp_path)
    (path.parent.parent / "val2017" / "000000000001.jpg").unlink()
    with pytest.raises(DataError, match="000000000001.jpg not found"):
        open_coco_dataset(path)
