"""End to end: a tiny NOCS R-CNN overfits a few synthetic frames until its NOCS maps give the poses.

The frames are ray-cast here with numpy (a box and a cylinder, each with its exact NOCS map and
depth), so the test depends on nothing but the model. After training, each object's predicted
mask and NOCS map, lifted with the frame's depth and fitted with ``fit_similarity``, must give the
GT pose within 5 degrees and 2 cm: targets, head, decoding, paste-back and fitter line up. The
cylinder is a can, trained with the symmetry loss and scored with the symmetric rotation error.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
from nocs_studio.categories import CAMERA, CAN, LAPTOP, is_symmetric
from nocs_studio.geometry import Intrinsics, backproject, rotation_angle_deg, rotation_from_axis_angle
from nocs_studio.geometry.similarity import fit_similarity
from nocs_studio.model import build_model
from nocs_studio.model.inference import to_image_predictions

W, H = 128, 96
INTRINSICS = Intrinsics(115.5, 115.5, 63.5, 47.5, W, H)  # the CAMERA camera at 1/5 size
FACE_COLOURS = np.array([[230, 25, 75], [60, 180, 75], [0, 130, 200], [245, 130, 48], [145, 30, 180], [240, 200, 40]]) / 255.0


def _pixel_rays() -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.stack([(u - INTRINSICS.cx) / INTRINSICS.fx, (v - INTRINSICS.cy) / INTRINSICS.fy, np.ones_like(u)], -1)


def _in_object_frame(rotation, translation, scale):
    """Rays as q(lambda) = lambda a + b in centred NOCS coordinates; lambda is the depth (ray z = 1)."""
    return _pixel_rays() @ rotation / scale, -(rotation.T @ translation) / scale


def _cast_box(rotation, translation, scale, extents):
    """Slab test: (depth or inf, NOCS, face index) per pixel for a box of NOCS ``extents``."""
    a, b = _in_object_frame(rotation, translation, scale)
    half = extents / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - b) / a, (half - b) / a
    near, far = np.nanmax(np.minimum(t1, t2), -1), np.nanmin(np.maximum(t1, t2), -1)
    hit = (far >= near) & (near > 0)
    q = np.where(hit, near, 0)[..., None] * a + b
    axis = (np.abs(q) / half).argmax(-1)
    face = 2 * axis + (np.take_along_axis(q, axis[..., None], -1)[..., 0] > 0)
    return np.where(hit, near, np.inf), q + 0.5, face


def _cast_cylinder(rotation, translation, scale, radius, height):
    """Cylinder about the NOCS y axis: (depth or inf, NOCS, 0 side / 1 cap) per pixel."""
    a, b = _in_object_frame(rotation, translation, scale)
    qa = a[..., 0] ** 2 + a[..., 2] ** 2
    qb = 2 * (a[..., 0] * b[0] + a[..., 2] * b[2])
    qc = b[0] ** 2 + b[2] ** 2 - radius**2
    disc = qb * qb - 4 * qa * qc
    with np.errstate(invalid="ignore", divide="ignore"):
        side = (-qb - np.sqrt(disc)) / (2 * qa)
        side = np.where((disc >= 0) & (np.abs(side * a[..., 1] + b[1]) <= height / 2) & (side > 0), side, np.inf)
        caps = []
        for y in (-height / 2, height / 2):
            lam = (y - b[1]) / a[..., 1]
            qx, qz = lam * a[..., 0] + b[0], lam * a[..., 2] + b[2]
            caps.append(np.where((qx * qx + qz * qz <= radius**2) & (lam > 0), lam, np.inf))
    depth = np.minimum(side, np.minimum(*caps))
    q = np.where(np.isfinite(depth), depth, 0)[..., None] * a + b
    return depth, q + 0.5, (depth < side).astype(int)


def _frame(objects, rng):
    """Compose objects by depth over a noise background; returns the image, target and GT."""
    depth = np.full((H, W), np.inf)
    nocs = np.zeros((H, W, 3))
    owner = np.full((H, W), -1)
    colour = rng.uniform(0.3, 0.5, (H, W, 3))
    for index, (class_id, rotation, translation, scale, shape) in enumerate(objects):
        if shape[0] == "box":
            d, q, part = _cast_box(rotation, translation, scale, shape[1])
        else:
            d, q, part = _cast_cylinder(rotation, translation, scale, *shape[1:])
        front = d < depth
        depth[front], nocs[front], owner[front] = d[front], q[front], index
        # texture: a colour per face, mixed with the NOCS value (so the position on a face is visible)
        colour[front] = 0.5 * FACE_COLOURS[(part[front] + 2 * index) % 6] + 0.5 * q[front]
    masks = np.stack([owner == i for i in range(len(objects))])
    boxes = []
    for mask in masks:
        rows, cols = np.nonzero(mask)
        boxes.append([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1])
    target = {
        "boxes": torch.tensor(boxes, dtype=torch.float32),
        "labels": torch.tensor([o[0] for o in objects]),
        "masks": torch.as_tensor(masks, dtype=torch.uint8),
        "nocs": torch.as_tensor(np.clip(nocs, 0, 1).transpose(2, 0, 1), dtype=torch.float32),
    }
    image = torch.as_tensor(colour.transpose(2, 0, 1), dtype=torch.float32)
    gt = [(o[0], o[1], o[2]) for o in objects]
    return image, target, np.where(np.isfinite(depth), depth, 0.0).astype(np.float32), gt


def _frames(rng):
    box = np.array([0.6, 0.45, 0.66]) / np.linalg.norm([0.6, 0.45, 0.66])
    flat = np.array([0.75, 0.12, 0.65]) / np.linalg.norm([0.75, 0.12, 0.65])
    can_height = 0.75
    can = ("cylinder", np.sqrt((1 - can_height**2) / 8), can_height)  # bbox diagonal 1

    def tilt(angle_max):
        return rotation_from_axis_angle(rng.normal(size=3), rng.uniform(0.3, angle_max))

    return [
        _frame([(CAMERA, tilt(1.0), np.array([-0.09, 0.0, 0.62]), 0.22, ("box", box)),
                (CAN, tilt(0.5), np.array([0.11, 0.01, 0.66]), 0.2, can)], rng),
        _frame([(LAPTOP, tilt(0.8), np.array([0.0, 0.02, 0.6]), 0.3, ("box", flat))], rng),
    ]


def _pose_errors(prediction, depth, gt):
    """(degrees, cm, mask IoU) per GT object from the best-scoring detection of its class."""
    errors = []
    for class_id, rotation, translation in gt:
        candidates = np.nonzero(prediction.class_ids == class_id)[0]
        assert len(candidates), f"class {class_id} not detected"
        k = candidates[0]
        mask = prediction.masks[k] & (depth > 0)
        points, (rows, cols) = backproject(depth, INTRINSICS, mask)
        fit = fit_similarity(prediction.nocs[k][rows, cols], points, rng=0)
        if is_symmetric(class_id):  # only the symmetry axis is defined
            cos = np.clip(fit.rotation[:, 1] @ rotation[:, 1], -1, 1)
            degrees = np.degrees(np.arccos(cos))
        else:
            degrees = float(rotation_angle_deg(fit.rotation, rotation))
        errors.append((float(degrees), 100 * float(np.linalg.norm(fit.translation - translation))))
    return errors


@functools.lru_cache(maxsize=2)
def train_tiny_model(*, seed: int = 0, steps: int = 80, head_lr_factor: float = 3.0):
    """Train the tiny model on the frames; return it (eval mode) and the frames. Cached: the
    session trains it once for this test and tests/test_pipeline.py (treat both as read-only)."""
    torch.manual_seed(seed)
    frames = _frames(np.random.default_rng(seed))
    images = [f[0] for f in frames]
    targets = [f[1] for f in frames]
    model = build_model("cpu", min_size=H, max_size=W)
    head = list(model.roi_heads.nocs_head.parameters())
    head_ids = {id(p) for p in head}
    rest = [p for p in model.parameters() if id(p) not in head_ids]
    # The NOCS head learns last (it needs the detector's RoIs); a higher rate lets it catch up.
    optimizer = torch.optim.AdamW([{"params": rest}, {"params": head, "lr": 1e-3 * head_lr_factor}],
                                  lr=1e-3, weight_decay=1e-4, fused=True)
    for _ in range(steps):
        losses = model(images, targets)
        optimizer.zero_grad()
        sum(losses.values()).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        optimizer.step()
    return model.eval(), frames


def overfit(*, seed: int = 0, steps: int = 80, head_lr_factor: float = 3.0):
    """Train the tiny model on the frames; return the (degrees, cm) errors per object."""
    model, frames = train_tiny_model(seed=seed, steps=steps, head_lr_factor=head_lr_factor)
    images = [f[0] for f in frames]
    with torch.no_grad():
        predictions = to_image_predictions(model(images))
    return [err for f, p in zip(frames, predictions) for err in _pose_errors(p, f[2], f[3])]


@pytest.fixture
def one_thread():
    """One torch thread: on a shared 2-core machine two threads stall each other (measured: 0.4 s
    vs 2-10 s a step while another process runs), and one is barely slower on an idle one."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.slow
def test_tiny_model_overfits_frames_until_the_fitted_poses_are_within_5_degrees_2_cm(one_thread):
    errors = overfit()
    assert len(errors) == 3
    for degrees, cm in errors:
        assert degrees < 5.0 and cm < 2.0, errors
