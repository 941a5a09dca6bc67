"""Detection labels: short text, no two overlapping (2D panel and 3D scene), and the default score threshold."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from nocs_studio.categories import BOWL, CLASS_COLORS, LAPTOP
from nocs_studio.geometry import Intrinsics, make_transform
from nocs_studio.io.sources import open_source
from viewer.app import App
from viewer.box_scene import write_box_scene
from viewer.display import DisplayOptions
from viewer.frame_cache import PreparedFrame
from viewer.image_panel import boxes_image, detection_labels
from nocs_studio.label_layout import label_text, overlaps, place_labels
from viewer.predictions import FramePredictions, PredictedObject
from viewer.scene_panel import label_sizes_norm

EXTENTS = np.array([0.6, 0.4, 0.5])


def _object(class_id, score, x=0.0, *, z=1.0, scale=0.2):
    return PredictedObject(class_id, score, make_transform(np.eye(3), [x, 0.0, z], scale), EXTENTS)


def test_label_text_is_short():
    assert label_text(BOWL, 0.3100) == "bowl 0.31"
    assert label_text(LAPTOP, 1.0) == "laptop 1.00"


def test_place_labels_known_layout():
    sizes = np.array([(40, 10)] * 3)
    rects = place_labels(np.array([(10, 50), (10, 50), (200, 50)]), sizes, bounds=(0, 0, 300, 100))
    # The first takes the place above its anchor; the second, at the same anchor, one label higher;
    # the third, far from both, its own preferred place.
    assert rects == [(10, 40, 50, 50), (10, 30, 50, 40), (200, 40, 240, 50)]
    # At the top edge a label goes below its anchor; at the right edge it is shifted in.
    assert place_labels(np.array([(10, 5)]), sizes[:1], bounds=(0, 0, 300, 100)) == [(10, 5, 50, 15)]
    assert place_labels(np.array([(290, 50)]), sizes[:1], bounds=(0, 0, 300, 100)) == [(260, 40, 300, 50)]


def test_a_crowd_at_one_place_keeps_what_fits_and_drops_the_rest():
    rects = place_labels(np.full((20, 2), 100.0), np.array([(40, 10)] * 20), bounds=(0, 0, 300, 200),
                         max_steps=3)
    placed = [r for r in rects if r is not None]
    assert len(placed) == 7 and rects[7:] == [None] * 13  # the anchor's place and 3 steps up and down
    assert not any(overlaps(a, b) for a, b in itertools.combinations(placed, 2))


def _prepared(objects, k):
    return PreparedFrame(0, "f", rgb=np.full((k.height, k.width, 3), 90, np.uint8), panel_intrinsics=k,
                         predictions=FramePredictions(tuple(objects)))


def test_two_boxes_at_nearly_one_place_get_two_labels_that_do_not_overlap_on_the_image():
    k = Intrinsics(200.0, 200.0, 159.5, 119.5, 320, 240)
    prepared = _prepared([_object(LAPTOP, 0.9), _object(LAPTOP, 0.8, x=0.003), _object(BOWL, 0.2, x=0.3)], k)
    options = DisplayOptions()  # threshold 0.5: the bowl is not labelled
    labels = detection_labels(prepared, options)
    assert [(i, text) for i, text, _ in labels] == [(0, "laptop 0.90"), (1, "laptop 0.80")]
    (_, _, first), (_, _, second) = labels
    assert not overlaps(first, second)
    # The best one sits on its box's top-left corner; the other was moved: at its own corner,
    # a pixel away, it would have covered the first.
    corner = np.array([159.5 - 200 * 0.06 / 0.95, 119.5 - 200 * 0.04 / 0.95])  # the box's near face, 5 cm ahead
    assert first[0] == round(corner[0]) and first[3] == round(corner[1])
    width, height = first[2] - first[0], first[3] - first[1]
    at_its_corner = (first[0] + 1, first[1], first[0] + 1 + width, first[1] + height)
    assert overlaps(at_its_corner, first) and second[1] != first[1]
    # Both are drawn: their background is the laptop's colour.
    image = boxes_image(prepared, options)
    for x0, y0, x1, y1 in (first, second):
        patch = image[y0:y1, x0:x1].reshape(-1, 3)
        assert (np.abs(patch - np.array(CLASS_COLORS[LAPTOP])).max(axis=1) == 0).mean() > 0.5
    # With the labels layer off, none.
    assert detection_labels(prepared, DisplayOptions(layers=frozenset({"detections"}))) == []


class _Fixed:
    """A prediction source with the same detections in every frame."""

    name = "fixed"

    def __init__(self, objects):
        self.objects = tuple(objects)

    def predict(self, index, frame):
        return FramePredictions(self.objects)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return write_box_scene(tmp_path_factory.mktemp("labels"), frames=1)


def test_3d_labels_of_two_boxes_at_nearly_one_place_do_not_overlap_and_low_scores_start_hidden(scene):
    laptop = scene.poses[0][0]
    near = make_transform(np.eye(3), [0.002, 0.0, 0.0]) @ laptop.rt
    objects = [PredictedObject(LAPTOP, 0.9, laptop.rt, laptop.extents),
               PredictedObject(LAPTOP, 0.8, near, laptop.extents),
               PredictedObject(BOWL, 0.31, laptop.rt, laptop.extents)]
    app = App(open_source(scene.root, gts_dir=scene.gts_dir), _Fixed(objects), port=0, point_budget=2000,
              prefetch=0)
    try:
        # Score threshold 0.5 at start: the 0.31 bowl is neither drawn, labelled nor listed.
        assert app.controls.score.value == pytest.approx(0.5) and DisplayOptions().score_threshold == 0.5
        assert app.scene.label_texts() == ["laptop 0.90", "laptop 0.80"]
        assert len(app.scene.node_names()) == 2 + 3 and len(app.table._rows) == 2  # 2 detections, 3 GT
        rects = []
        for label, size in zip(app.scene._labels[:2], label_sizes_norm(app.scene.label_texts())):
            x, y, z = np.asarray(label.position)
            rects.append((x / z, y / z - size[1], x / z + size[0], y / z))  # bottom-left anchored
        assert not overlaps(*rects, gap=-1e-9)  # (they may touch)
        # Shown at their boxes' top-left corners, the second label would have covered the first.
        assert abs(rects[1][1] - rects[0][1]) >= label_sizes_norm(["laptop 0.80"])[0, 1] * 0.99
        app.controls.score.value = 0.0
        texts = app.scene.label_texts()
        assert sorted(texts) == ["bowl 0.31", "laptop 0.80", "laptop 0.90"]
    finally:
        app.stop()
