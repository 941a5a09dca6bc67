"""Seeded synthetic detector results (ground truth plus perturbed predictions) for eval benches and tests."""

from __future__ import annotations

import numpy as np

from nocs_studio.categories import MUG, OBJECT_CLASS_IDS
from nocs_studio.geometry.transforms import make_transform, random_rotation, rotation_from_axis_angle
from nocs_studio.io.results import ImageResult


def _random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    rotation = random_rotation(rng)
    translation = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.5, 1.5)])
    return rotation, translation, float(rng.uniform(0.1, 0.3))


def _random_extents(rng: np.random.Generator) -> np.ndarray:
    extents = rng.uniform(0.3, 1.0, size=3)
    return extents / np.linalg.norm(extents)


def synthetic_results(
    num_images: int,
    *,
    seed: int,
    max_objects: int = 6,
    miss_rate: float = 0.15,
    max_false_positives: int = 2,
    rotation_noise_deg: float = 6.0,
    translation_noise_cm: float = 2.0,
    size_noise: float = 0.05,
    score_step: float | None = None,
    empty_images: int = 0,
) -> list[ImageResult]:
    """Images with 1..``max_objects`` random GT objects and predictions near them.

    Each GT object (random class, pose, size; mugs with random handle visibility) is detected with
    probability ``1 - miss_rate`` as the GT perturbed by a random rotation (uniform angle up to
    ``rotation_noise_deg``), a Gaussian shift (``translation_noise_cm`` per axis) and a relative
    size error (``size_noise``); up to ``max_false_positives`` random boxes are added per image.
    Scores are uniform, rounded to ``score_step`` when given (to create ties). The first
    ``empty_images`` images have neither GT nor predictions.
    """
    rng = np.random.default_rng(seed)
    results = []
    for index in range(num_images):
        gt_ids, gt_rts, gt_scales, gt_visible = [], [], [], []
        pred_ids, pred_rts, pred_scales, pred_scores = [], [], [], []
        num_gt = 0 if index < empty_images else int(rng.integers(1, max_objects + 1))
        for _ in range(num_gt):
            class_id = int(rng.choice(OBJECT_CLASS_IDS))
            rotation, translation, scale = _random_pose(rng)
            extents = _random_extents(rng)
            gt_ids.append(class_id)
            gt_rts.append(make_transform(rotation, translation, scale))
            gt_scales.append(extents)
            gt_visible.append(int(rng.integers(0, 2)) if class_id == MUG else 1)
            if rng.random() < miss_rate:
                continue
            axis = rng.normal(size=3)
            delta = rotation_from_axis_angle(axis, np.radians(rng.uniform(0, rotation_noise_deg)))
            shift = rng.normal(scale=translation_noise_cm / 100.0, size=3)
            pred_ids.append(class_id)
            pred_scale = scale * (1 + rng.normal(scale=size_noise))
            pred_rts.append(make_transform(delta @ rotation, translation + shift, pred_scale))
            pred_scales.append(extents * (1 + rng.normal(scale=size_noise, size=3)))
            pred_scores.append(rng.uniform(0.3, 1.0))
        if index >= empty_images:
            for _ in range(int(rng.integers(0, max_false_positives + 1))):
                rotation, translation, scale = _random_pose(rng)
                pred_ids.append(int(rng.choice(OBJECT_CLASS_IDS)))
                pred_rts.append(make_transform(rotation, translation, scale))
                pred_scales.append(_random_extents(rng))
                pred_scores.append(rng.uniform(0.0, 0.8))
        scores = np.array(pred_scores, dtype=np.float64)
        if score_step is not None:
            scores = np.round(scores / score_step) * score_step
        results.append(
            ImageResult(
                source="",
                image_id=index,
                image_path=f"synthetic/{index:04d}",
                gt_class_ids=np.array(gt_ids, dtype=np.int64),
                gt_rts=np.array(gt_rts, dtype=np.float64).reshape(-1, 4, 4),
                gt_scales=np.array(gt_scales, dtype=np.float64).reshape(-1, 3),
                gt_handle_visibility=np.array(gt_visible, dtype=np.int64),
                gt_bboxes=np.zeros((len(gt_ids), 4), dtype=np.int64),
                pred_class_ids=np.array(pred_ids, dtype=np.int64),
                pred_bboxes=np.tile(np.array([[10, 20, 110, 140]], dtype=np.int64), (len(pred_ids), 1)),
                pred_scores=scores.astype(np.float32),
                pred_rts=np.array(pred_rts, dtype=np.float64).reshape(-1, 4, 4),
                pred_scales=np.array(pred_scales, dtype=np.float64).reshape(-1, 3),
            )
        )
    return results
