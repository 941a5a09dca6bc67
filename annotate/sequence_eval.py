"""The engine's accuracy on a generated sequence (``nocs-studio generate --sequence``), end to end.

What a user does, through the Python API, with the generator's ground truth kept aside: track the
camera with the poses withheld, click each object once (the most interior pixel of its mask in the
frame where it shows most, lifted through that frame's measured depth), initialise its box, refine
it by ICP (its scan from ``obj_models/``, or the class template), export the labels, and read the
export back with the project's NOCS reader. Compared with the truth:

- ``ate_mm``: camera trajectory error after the best rigid alignment;
- per object: rotation error (about the y axis only for symmetric classes), centre error and the
  largest relative extent error, in the GT world (the estimate mapped by the ATE alignment);
- ``mask_iou``: mean over (object, frame) pairs where the GT object shows, of the exported mask's
  IoU with the GT mask;
- ``nocs_mae``: mean absolute NOCS error over the pixels both masks cover; for symmetric classes
  after the best rotation about y (their NOCS yaw is arbitrary, as in the NOCS loss).

Behind ``tests/test_annotate_accuracy.py`` and ``python -m annotate.sequence_eval``.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nocs_studio.categories import is_symmetric
from nocs_studio.frames import Sequence
from nocs_studio.geometry import make_transform, rotation_about_y

from .init_objects import click_to_world, init_box_from_click
from .object_model import load_scan
from .reconstruct import reconstruct
from .refine import refine_object
from .render_labels import LabelObject
from .tracking import absolute_trajectory_error


def _interior_pixel(mask: np.ndarray) -> tuple[int, int]:
    """(u, v) of the mask pixel farthest from its border (where a user would click)."""
    import cv2

    distance = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    v, u = np.unravel_index(int(np.argmax(distance)), mask.shape)
    return int(u), int(v)


@dataclass(frozen=True)
class TruthObject:
    """A generated sequence's object in its world frame.

    Attributes:
        instance_id / class_id / model_id: from the meta file.
        world_pose: 4x4 rigid object-to-world pose (box centre, canonical axes).
        size_m: (3,) metric box extents.
        handle_visible: in ``best_frame``.
        best_frame: the frame it shows most in.
    """

    instance_id: int
    class_id: int
    model_id: str
    world_pose: np.ndarray
    size_m: np.ndarray
    handle_visible: bool
    best_frame: int


def truth_objects(frames: list, camera_to_world: np.ndarray) -> list[TruthObject]:
    """The GT category objects of a sequence's frames (with GT), each from the frame it shows most in."""
    best: dict[int, tuple[int, int]] = {}
    for index, frame in enumerate(frames):
        for inst in frame.gt.objects():
            count = int(inst.mask.sum())
            if inst.pose is not None and count > best.get(inst.instance_id, (0, -1))[0]:
                best[inst.instance_id] = (count, index)
    out = []
    for instance_id in sorted(best):
        index = best[instance_id][1]
        inst = next(i for i in frames[index].gt.objects() if i.instance_id == instance_id)
        pose = inst.pose
        world = np.asarray(camera_to_world[index]) @ make_transform(pose.rotation, pose.translation)
        out.append(TruthObject(instance_id, inst.class_id, inst.model_id, world, pose.size_m, pose.handle_visible, index))
    return out


def _rotation_error_deg(estimate: np.ndarray, truth: np.ndarray, symmetric: bool) -> float:
    if symmetric:
        return float(np.degrees(np.arccos(np.clip(estimate[:, 1] @ truth[:, 1], -1.0, 1.0))))
    return float(np.degrees(np.arccos(np.clip((np.trace(estimate @ truth.T) - 1) / 2, -1.0, 1.0))))


def _nocs_error(estimate: np.ndarray, truth: np.ndarray, symmetric: bool) -> np.ndarray:
    """Per-pixel mean absolute NOCS error (symmetric: after the best rotation about y)."""
    if not symmetric or len(estimate) == 0:
        return np.abs(estimate - truth).mean(axis=1)
    sample = np.linspace(0, len(estimate) - 1, min(len(estimate), 2000)).astype(int)
    angles = np.radians(np.arange(0, 360, 1.0))
    rotations = rotation_about_y(angles)  # (A, 3, 3)
    centred = estimate[sample] - 0.5
    turned = np.einsum("aij,nj->ani", rotations, centred) + 0.5
    best = int(np.argmin(np.abs(turned - truth[sample][None]).mean(axis=(1, 2))))
    return np.abs((estimate - 0.5) @ rotations[best].T + 0.5 - truth).mean(axis=1)


def evaluate_sequence(
    root: str | Path,
    *,
    split: str = "test",
    scene: int = 1,
    model_kinds: tuple[str, ...] = ("scans", "templates"),
    withhold_poses: bool = True,
    export_dir: str | Path | None = None,
) -> dict:
    """Annotate a generated sequence with the engine and compare with its ground truth.

    Args:
        root: the generated dataset's root (``real/``, ``gts/``, ``obj_models/``).
        split / scene: which sequence.
        model_kinds: ``"scans"`` (refine with the instances' scans) and / or ``"templates"`` (the
            class templates sized to the boxes); the reconstruction is shared.
        withhold_poses: track the camera (else take the sequence's poses).
        export_dir: where to export (default: a temporary folder, removed afterwards); the last
            kind's export stays there.

    Returns:
        JSON-ready figures: ``ate_mm`` and timings, and per model kind the figures of the module
        docstring with per-object details.
    """
    from nocs_studio.io.dataset import open_nocs_sequence

    root = Path(root)
    truth_sequence = open_nocs_sequence(root / "real" / split / f"scene_{scene}", gts_dir=root / "gts")
    frames = [truth_sequence[i] for i in range(len(truth_sequence))]  # read once: tracking, clicks and scoring share them
    sequence = Sequence(truth_sequence.frame_ids, lambda i: frames[i],
                        camera_to_world=None if withhold_poses else truth_sequence.camera_to_world)
    timings = {}
    start = time.perf_counter()
    rec = reconstruct(sequence)
    timings["reconstruct_s"] = time.perf_counter() - start
    ate, alignment = absolute_trajectory_error(rec.camera_to_world, truth_sequence.camera_to_world)
    out = {
        "frames": len(frames),
        "image": f"{frames[0].intrinsics.width}x{frames[0].intrinsics.height}",
        "pose_source": rec.pose_source,
        "ate_mm": round(1000 * ate, 3),
        "tracking_warnings": len(rec.warnings),
        "reconstruct_s": round(timings["reconstruct_s"], 1),
    }
    for kind in model_kinds:
        if kind not in ("scans", "templates"):
            raise ValueError(f"model kinds are 'scans' and 'templates', got {kind!r}")
        out[kind] = _annotate_and_score(root, split, scene, frames, sequence, truth_sequence, rec, alignment,
                                        with_scans=kind == "scans", export_dir=export_dir)
    return out


def _annotate_and_score(root, split, scene, frames, sequence, truth_sequence, rec, alignment, *, with_scans: bool,
                        export_dir) -> dict:
    """Click, initialise, refine and export every GT object; score against the truth."""
    from nocs_studio.io.dataset import open_nocs_dataset

    from .export import export_real275

    timings = {}

    objects, details = [], []
    start = time.perf_counter()
    for truth in truth_objects(frames, truth_sequence.camera_to_world):
        index = truth.best_frame
        frame = frames[index]
        inst = next(i for i in frame.gt.objects() if i.instance_id == truth.instance_id)
        truth_pose, truth_rotation = truth.world_pose, truth.world_pose[:3, :3]
        instance_id = truth.instance_id
        u, v = _interior_pixel(inst.mask)
        click = click_to_world(u, v, frame.depth_m, frame.intrinsics, rec.camera_to_world[index])
        init = init_box_from_click(rec.measured_points, click, rec.plane, normals=rec.measured_normals,
                                   class_id=inst.class_id)
        model = None
        if with_scans:
            mesh = root / "obj_models" / f"real_{split}" / f"{inst.model_id}.obj"
            model = load_scan(mesh, class_id=inst.class_id, expected_size_m=init.size_m)
        refined = refine_object(rec.measured_points, world_pose=init.world_pose, size_m=init.size_m,
                                class_id=inst.class_id, model=model, plane=rec.plane)
        estimate = alignment @ refined.world_pose
        symmetric = is_symmetric(inst.class_id, inst.pose.handle_visible)
        size_truth = inst.pose.size_m
        details.append({
            "instance_id": instance_id, "class_id": inst.class_id, "name": inst.model_id,
            "rotation_deg": round(_rotation_error_deg(estimate[:3, :3], truth_rotation, symmetric), 3),
            "translation_mm": round(1000 * float(np.linalg.norm(estimate[:3, 3] - truth_pose[:3, 3])), 3),
            "size_percent": round(100 * float(np.max(np.abs(refined.size_m / size_truth - 1))), 3),
            "init_size_percent": round(100 * float(np.max(np.abs(init.size_m / size_truth - 1))), 3),
            "fitness": round(refined.fitness, 3),
        })
        objects.append(LabelObject(len(objects) + 1, inst.class_id, refined.model, refined.world_pose, inst.model_id))
    timings["init_refine_s"] = time.perf_counter() - start

    with tempfile.TemporaryDirectory() as scratch:
        out = Path(export_dir) if export_dir is not None else Path(scratch) / "export"
        start = time.perf_counter()
        export_real275(out, sequence, rec.camera_to_world, objects, split=split, scene=scene)
        timings["export_s"] = time.perf_counter() - start
        exported = open_nocs_dataset(out / "real" / split / f"scene_{scene}", gts_dir=out / "gts")
        ious, nocs_errors = [], []
        for index, frame in enumerate(frames):
            labels = {i.instance_id: i for i in exported[index].gt.instances}
            for obj, detail in zip(objects, details):
                gt_inst = next((i for i in frame.gt.objects() if i.instance_id == detail["instance_id"]), None)
                if gt_inst is None or not gt_inst.mask.any():
                    continue
                mine = labels[obj.instance_id]
                union = np.count_nonzero(gt_inst.mask | mine.mask)
                ious.append(np.count_nonzero(gt_inst.mask & mine.mask) / union)
                both = gt_inst.mask & mine.mask
                if both.any():
                    symmetric = is_symmetric(obj.class_id, gt_inst.pose.handle_visible if gt_inst.pose else True)
                    nocs_errors.append(_nocs_error(mine.nocs[both], gt_inst.nocs[both], symmetric))
    nocs = np.concatenate(nocs_errors) if nocs_errors else np.zeros(0)
    worst = lambda key: max(d[key] for d in details) if details else None
    return {
        "objects": len(details),
        "max_rotation_deg": worst("rotation_deg"),
        "max_translation_mm": worst("translation_mm"),
        "max_size_percent": worst("size_percent"),
        "mask_iou": round(float(np.mean(ious)), 4) if ious else None,
        "nocs_mae": round(float(nocs.mean()), 4) if len(nocs) else None,
        "timings": {k: round(v, 1) for k, v in timings.items()},
        "per_object": details,
    }


def main(argv: list[str] | None = None) -> None:
    """``python -m annotate.sequence_eval ROOT [--models scans,templates] [--with-poses]``: print the figures as JSON."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", help="a dataset made by nocs-studio generate --sequence")
    parser.add_argument("--scene", type=int, default=1)
    parser.add_argument("--split", default="test")
    parser.add_argument("--models", default="scans,templates", help="comma-separated: scans, templates")
    parser.add_argument("--with-poses", action="store_true", help="use the sequence's camera poses instead of tracking")
    args = parser.parse_args(argv)
    print(json.dumps(evaluate_sequence(args.root, split=args.split, scene=args.scene, model_kinds=tuple(args.models.split(',')),
                                       withhold_poses=not args.with_poses), indent=1))


if __name__ == "__main__":
    main()
