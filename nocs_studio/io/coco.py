"""COCO instance annotations as a masks-only training source (the paper's third source, no NOCS loss).

``open_coco_dataset("annotations/instances_train2017.json")`` reads a COCO-format annotation file
and gives the images that show at least one object of a NOCS class, as ``Frame`` objects whose
labels carry masks and classes but no NOCS maps (the NOCS loss skips them) and whose depth is all
zero (COCO has none). COCO categories map to NOCS classes by name (``COCO_TO_NOCS``): COCO has no
camera or can category; its ``cup`` covers the NOCS ``mug``. Crowd annotations (``iscrowd = 1``)
are not targets, as in Mask R-CNN training.

Images are looked up, in order, under ``images_dir`` when given, the annotation file's folder, and
COCO's own layout (``ROOT/annotations/instances_SPLIT.json`` with images in ``ROOT/SPLIT/``).

Masks: polygons are filled with OpenCV; RLE masks (``{"counts", "size"}``), uncompressed (a list
of run lengths) or compressed (COCO's string form), are decoded here: the format is a few lines
of arithmetic and a dependency (pycocotools) only for it would not pay.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..categories import CLASS_IDS
from ..errors import DataError
from ..frames import Frame, FrameLabels, InstanceLabel
from ..geometry import Intrinsics

COCO_TO_NOCS = {"bottle": "bottle", "bowl": "bowl", "cup": "mug", "laptop": "laptop"}
"""COCO category name -> NOCS class name (COCO has no camera or can)."""

NOMINAL_FOCAL_FRACTION = 0.9
"""Focal length of the placeholder intrinsics, as a fraction of the image width (COCO has none)."""


def decode_rle(counts, height: int, width: int) -> np.ndarray:
    """A COCO RLE mask (run lengths over the column-major pixels, starting with 0s) as (H, W) bool.

    ``counts`` is a list of ints (uncompressed RLE) or COCO's compressed string: each count is
    stored in 5-bit groups as characters from 48 ('0'), low group first, 0x20 meaning "more groups
    follow" and 0x10 in the last group the sign; from the third count on the stored value is the
    difference to the count two places before.
    """
    if isinstance(counts, (bytes, str)):
        counts = _decode_counts(counts.decode("ascii") if isinstance(counts, bytes) else counts)
    flat = np.zeros(height * width, dtype=bool)
    position, value = 0, False
    for run in counts:
        run = int(run)
        if run < 0 or position + run > flat.size:
            raise ValueError(f"RLE runs exceed the {height}x{width} mask")
        if value:
            flat[position:position + run] = True
        position += run
        value = not value
    return flat.reshape(width, height).T


def _decode_counts(text: str) -> list[int]:
    counts: list[int] = []
    index = 0
    while index < len(text):
        value, shift, more = 0, 0, True
        while more:
            if index >= len(text):
                raise ValueError("compressed RLE string ends inside a count")
            group = ord(text[index]) - 48
            value |= (group & 0x1F) << shift
            more = bool(group & 0x20)
            index += 1
            shift += 5
            if not more and group & 0x10:
                value |= -1 << shift
        if len(counts) > 2:
            value += counts[-2]
        counts.append(value)
    return counts


def annotation_mask(segmentation, height: int, width: int) -> np.ndarray:
    """The (H, W) bool mask of one annotation's ``segmentation`` (polygons or RLE)."""
    import cv2

    if isinstance(segmentation, dict):
        size = segmentation.get("size", [height, width])
        if list(size) != [height, width]:
            raise ValueError(f"RLE size {size} differs from the image's {height}x{width}")
        return decode_rle(segmentation["counts"], height, width)
    mask = np.zeros((height, width), dtype=np.uint8)
    polygons = [np.round(np.asarray(p, dtype=np.float64).reshape(-1, 2)).astype(np.int32)
                for p in segmentation if len(p) >= 6]
    if polygons:
        cv2.fillPoly(mask, polygons, 1)
    return mask.astype(bool)


class CocoDataset:
    """The images of a COCO annotation file that show NOCS classes, loaded lazily by index.

    Use ``open_coco_dataset`` to build one. Frames have ``gt`` labels without NOCS maps or poses
    and an all-zero depth.

    Attributes:
        root: the annotation file.
        images_dir: where the image files were found.
    """

    def __init__(self, root: Path, images_dir: Path, images: list[dict], annotations: dict[int, list[dict]],
                 class_of_category: dict[int, int]):
        self.root = root
        self.images_dir = images_dir
        self._images = images
        self._annotations = annotations
        self._class_of_category = class_of_category

    def __len__(self) -> int:
        return len(self._images)

    def __getitem__(self, index: int) -> Frame:
        return self.load_frame(index)

    def __iter__(self) -> Iterator[Frame]:
        return (self.load_frame(i) for i in range(len(self)))

    def load_frame(self, index: int) -> Frame:
        """Read image ``index`` and its NOCS-class annotations.

        Raises:
            DataError: naming the file, for a missing or unreadable image or a bad segmentation.
        """
        from .nocs_files import read_color

        image = self._images[index]
        path = self.images_dir / image["file_name"]
        rgb = read_color(path)
        height, width = rgb.shape[:2]
        instances = []
        for number, annotation in enumerate(self._annotations.get(image["id"], ()), start=1):
            try:
                mask = annotation_mask(annotation["segmentation"], height, width)
            except (KeyError, TypeError, ValueError) as error:
                raise DataError(self.root, f"annotation {annotation.get('id')} of {image['file_name']}: "
                                f"bad segmentation ({error})") from None
            instances.append(InstanceLabel(instance_id=number,
                                           class_id=self._class_of_category[annotation["category_id"]], mask=mask))
        focal = NOMINAL_FOCAL_FRACTION * width
        intrinsics = Intrinsics(focal, focal, (width - 1) / 2, (height - 1) / 2, width, height)
        return Frame(rgb=rgb, depth_m=np.zeros((height, width), np.float32), intrinsics=intrinsics,
                     frame_id=Path(image["file_name"]).stem, gt=FrameLabels(tuple(instances)))


def _image_roots(annotation_file: Path, images_dir: Path | None) -> list[Path]:
    if images_dir is not None:
        return [images_dir]
    roots = [annotation_file.parent]
    stem = annotation_file.stem
    if stem.startswith("instances_"):  # COCO's layout: ROOT/annotations/instances_SPLIT.json, ROOT/SPLIT/
        roots.append(annotation_file.parent.parent / stem[len("instances_"):])
    return roots


def open_coco_dataset(annotation_file: str | os.PathLike, *, images_dir: str | os.PathLike | None = None) -> CocoDataset:
    """Open a COCO instances file as a masks-only source of NOCS classes (see the module docstring).

    Raises:
        DataError: a missing or unparsable file, no image with a NOCS class, images not found.
    """
    path = Path(annotation_file)
    if not path.is_file():
        raise DataError(path, "COCO annotation file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        categories = {int(c["id"]): str(c["name"]) for c in data["categories"]}
        images = {int(i["id"]): i for i in data["images"]}
        raw_annotations = data["annotations"]
    except (ValueError, UnicodeDecodeError) as error:
        raise DataError(path, f"not a valid JSON file: {error}") from None
    except (KeyError, TypeError) as error:
        raise DataError(path, f"not a COCO instances file (missing or bad {error})") from None
    class_of_category = {cid: CLASS_IDS[COCO_TO_NOCS[name]] for cid, name in categories.items() if name in COCO_TO_NOCS}
    annotations: dict[int, list[dict]] = {}
    for annotation in raw_annotations:
        if annotation.get("category_id") in class_of_category and not annotation.get("iscrowd", 0):
            annotations.setdefault(int(annotation["image_id"]), []).append(annotation)
    kept = [images[i] for i in sorted(annotations) if i in images]
    if not kept:
        raise DataError(path, f"no image shows a NOCS class (COCO categories {', '.join(COCO_TO_NOCS)})")
    roots = _image_roots(path, Path(images_dir) if images_dir is not None else None)
    found = next((root for root in roots if (root / kept[0]["file_name"]).is_file()), None)
    if found is None:
        raise DataError(path, f"image {kept[0]['file_name']} not found under {', '.join(map(str, roots))} "
                        "(give the images folder)")
    return CocoDataset(path, found, kept, annotations, class_of_category)
