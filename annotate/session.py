"""An annotation session: a sequence, its project (labels), its reconstruction, and the engine's actions.

What ``nocs-studio annotate`` runs and what the viewer's annotation mode will call: open a
sequence (a REAL275 folder or an RGB-D folder, or one frame of either as its own scene:
``annotate.open_frames``) and its project (reconstructing once; later sessions reuse the project's saved
trajectory, so the labels keep their world frame), add an object from a click (box
initialisation, then ICP of its scan or the class template), add the objects the model finds on a
keyframe (``add_objects_from_model``), re-refine one, review (``annotate.quality.review_frames``), export.

A frame whose depth PNG is missing or unreadable does not stop the session: it is loaded with no
depth (all zero, the format's "no measurement") and listed in ``frames_without_depth``; tracking and
fusion skip it (``annotate.tracking``), its labels still render from its camera pose (nothing
occludes them), the review flags it ``missing_depth``, and the export keeps it, numbered as in the
sequence, with an all-zero depth PNG (the network trains on colour; a pose evaluation finds no
depth there and fits nothing).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from nocs_studio.categories import class_name
from nocs_studio.errors import NocsError
from nocs_studio.frames import Sequence

from .init_objects import click_to_world, init_box_from_click
from .object_model import load_scan
from .open_frames import SINGLE_FRAME_SOURCE, default_project_dir, open_frames
from .reconstruct import Reconstruction, reconstruct
from .refine import Refinement, refine_object
from .store import LabelStore
from .trajectory_file import TRAJECTORY_FILE, load_trajectory, save_trajectory, with_saved_trajectory


MIN_REFINED_FITNESS = 0.15
"""Below this share of its points on the model, a click's refinement is not kept (the click box is):
seen on real frames: a laptop seen from behind its lid (0.09-0.10) and merged neighbours (0.09-0.11);
the correct template fits on the same frames reached 0.32-0.98."""


def _with_saved_quality(result: Reconstruction, saved) -> Reconstruction:
    """The reconstruction fused with a saved trajectory, with the tracking's quality and source as saved.

    Fusing with known poses marks every frame tracked; a frame whose pose the tracker only predicted
    (no depth, tracking lost) must stay marked as such for the review.
    """
    from .tracking import TrackingQuality

    known = {w.partition(":")[0] for w in saved.warnings}
    extra = tuple(w for w in result.quality.warnings if w.partition(":")[0] not in known)
    quality = TrackingQuality(saved.fitness, result.quality.inlier_rmse, saved.tracked, saved.warnings + extra)
    return replace(result, quality=quality, pose_source=saved.pose_source)


@dataclass
class AnnotationSession:
    """An open sequence with its label store and reconstruction.

    Attributes:
        sequence: the frames (the project's saved camera poses attached once reconstructed).
        store: the project's labels.
        reconstruction: the fused scene, trajectory and support plane.
        project_dir: the project folder.
        depth_problems: frame index -> why its depth could not be read (the frame has no depth).
        single_frame: the frame's name when the project labels one frame of a folder (its camera is
            the world, its depth points the scene), else None.
    """

    sequence: Sequence
    store: LabelStore
    reconstruction: Reconstruction
    project_dir: Path
    depth_problems: dict[int, str] = field(default_factory=dict)
    single_frame: str | None = None

    @property
    def frames_without_depth(self) -> tuple[int, ...]:
        """Indices of the frames whose depth file is missing or unreadable (loaded with no depth)."""
        return tuple(sorted(self.depth_problems))

    @classmethod
    def open(
        cls,
        sequence_path: str | os.PathLike,
        *,
        project_dir: str | os.PathLike | None = None,
        gts_dir: str | os.PathLike | None = None,
        track: bool = False,
        frame: str | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> AnnotationSession:
        """Open a sequence (or one frame of it) and its project, reconstructing when the project has no trajectory.

        Args:
            sequence_path: the frame folder (``real/test/scene_1``) or RGB-D folder (``color/``,
                ``depth/``, ``intrinsics.json``); without camera poses the camera is tracked.
            project_dir: the project folder (default ``default_project_dir``).
            gts_dir: GT pickles to show beside the labels (not used by the engine itself).
            track: track the camera even when the sequence has poses (first reconstruction only).
            frame: label only this frame (a name, or an index) as its own static scene: the world is
                its camera, nothing is tracked.
            progress: ``progress(done, total)`` per reconstructed frame.

        Raises:
            DataError: unreadable sequence or project files (naming the file); CAMERA data.
            NocsError: ``track`` with ``frame``.
        """
        if track and frame is not None:
            raise NocsError("--track applies to sequences: a single frame (--frame) is its own world, nothing to track")
        opened = open_frames(sequence_path, frame=frame, gts_dir=gts_dir)
        sequence, depth_problems = opened.sequence, opened.depth_problems
        project = (Path(project_dir) if project_dir is not None
                   else default_project_dir(sequence_path, frame=opened.single_frame))
        store = LabelStore.open(project, sequence=Path(sequence_path).resolve())
        try:
            saved = load_trajectory(project)
            if saved is not None:
                sequence = with_saved_trajectory(sequence, saved, path=project / TRAJECTORY_FILE)
                result = _with_saved_quality(reconstruct(sequence, progress=progress), saved)
            else:
                result = reconstruct(sequence, use_sequence_poses=not track, progress=progress)
                if opened.single_frame is not None:
                    result = replace(result, pose_source=SINGLE_FRAME_SOURCE)
                save_trajectory(project, sequence, result)
                sequence = Sequence(list(sequence.frame_ids), sequence.__getitem__, camera_to_world=result.camera_to_world)
        except BaseException:
            store.close()
            raise
        return cls(sequence, store, result, project, depth_problems, opened.single_frame)

    def close(self) -> None:
        """Close the label store (final snapshot)."""
        self.store.close()

    def __enter__(self) -> AnnotationSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def add_object_from_click(
        self,
        frame_index: int,
        u: float,
        v: float,
        *,
        class_id: int,
        mesh_path: str | os.PathLike | None = None,
        instance_name: str = "",
        refine: bool = True,
    ) -> tuple[str, Refinement | None]:
        """Add the object under pixel (u, v) of a frame: box from the click, then ICP; saved at once.

        Args:
            frame_index: the clicked frame.
            u / v: the pixel.
            class_id: the object's class.
            mesh_path: its scan, if there is one (its units are checked against the box).
            instance_name: its name (default: the scan's file name, else ``<class>_<id>``).
            refine: run ICP (else the object keeps the click box, status ``draft``).

        Returns:
            ``(object id, refinement or None)``.

        Raises:
            InitError: nothing above the table at the click. DataError: a bad mesh file.
        """
        rec = self.reconstruction
        if rec.plane is None:
            from .init_objects import InitError

            raise InitError("no support plane was found: place the object by hand")
        frame = self.sequence[frame_index]
        click = click_to_world(u, v, frame.depth_m, frame.intrinsics, rec.camera_to_world[frame_index])
        points, normals, cut = self._scene_points(frame_index, u, v, click, class_id)
        init = init_box_from_click(points, click, rec.plane, normals=normals, class_id=class_id)
        pose, size, result, status = init.world_pose, init.size_m, None, "draft"
        if refine:
            model = None if mesh_path is None else load_scan(mesh_path, class_id=class_id, expected_size_m=init.size_m)
            result = refine_object(points, world_pose=pose, size_m=size, class_id=class_id, model=model,
                                   plane=rec.plane)
            extra = []
            if result.fitness >= MIN_REFINED_FITNESS:
                pose, size, status = result.world_pose, result.size_m, "refined"
            else:
                extra.append(f"the model fits {100 * result.fitness:.0f}% of the points: kept the click box "
                             "(status draft; place it by hand)")
            if cut:
                extra.append("the object reaches the image border: the part outside is not in its box")
            result = replace(result, warnings=result.warnings + tuple(extra))
        name = instance_name or (Path(mesh_path).stem if mesh_path is not None else "")
        object_id = self.store.add_object(class_id=class_id, world_pose=pose, size_m=size, instance_name=name,
                                          mesh_path=None if mesh_path is None else os.fspath(Path(mesh_path).resolve()),
                                          status=status)
        return object_id, result

    def _scene_points(self, frame_index: int, u: float, v: float, click: np.ndarray,
                      class_id: int) -> tuple[np.ndarray, np.ndarray, bool]:
        """The scene points (and normals) an object clicked at (u, v) is segmented and refined in.

        A sequence's fused points, all of them; a single frame's, only the object's
        (``annotate.click_region``: touching neighbours split at depth jumps and ramps).

        Returns:
            ``(points, normals, cut)``: ``cut`` when a single frame's object reaches the image border.
        """
        rec = self.reconstruction
        if self.single_frame is None:
            return rec.measured_points, rec.measured_normals, False
        from .click_region import single_frame_object_index

        frame = self.sequence[frame_index]
        index, cut = single_frame_object_index(u, v, click, frame.depth_m, frame.intrinsics,
                                               rec.camera_to_world[frame_index], rec.plane, rec.measured_points,
                                               class_id)
        return rec.measured_points[index], rec.measured_normals[index], cut

    def add_objects_from_model(
        self,
        predictor,
        frame_index: int,
        *,
        min_score: float = 0.5,
        refine: bool = False,
    ) -> list[str]:
        """Add the objects the predictor finds on a keyframe (``init_from_model.propose_objects``); saved at once.

        Proposals that duplicate an object already labelled are skipped. Each new object is one
        edit (an undo removes the last one added).

        Args:
            predictor: a ``nocs_studio.pipeline.Predictor`` (or anything with its ``predict``).
            frame_index: the keyframe.
            min_score: detections scoring lower are ignored.
            refine: run ICP of the class template on each (status ``refined``); else the boxes
                stay as proposed, status ``draft``.

        Returns:
            The new objects' ids, in descending score order.
        """
        from .init_from_model import propose_objects

        proposals = propose_objects(predictor, self.sequence, self.reconstruction, frame_index, min_score=min_score,
                                    existing=self.store.labels)
        added = []
        for proposal in proposals:
            pose, size, status = proposal.world_pose, proposal.size_m, "draft"
            if refine:
                try:
                    result = refine_object(self.reconstruction.measured_points, world_pose=pose, size_m=size,
                                           class_id=proposal.class_id, plane=self.reconstruction.plane)
                except ValueError:  # too few scene points in the box: keep the proposal as it is
                    result = None
                if result is not None:
                    pose, size, status = result.world_pose, result.size_m, "refined"
            added.append(self.store.add_object(class_id=proposal.class_id, world_pose=pose, size_m=size,
                                               status=status))
        return added

    def refine(self, object_id: str) -> Refinement:
        """Refine an object from its current pose and size (its scan or the template); saved at once."""
        from .propagate import object_model

        label = self.store.labels.objects[object_id]
        model = object_model(label, base_dir=self.project_dir) if label.mesh_path else None
        points = self.reconstruction.measured_points
        if self.single_frame is not None:  # the region under the box's centre, as for a click there
            from nocs_studio.geometry import project

            from .init_objects import InitError

            frame, pose = self.sequence[0], self.reconstruction.camera_to_world[0]
            centre = np.linalg.inv(pose) @ label.world_pose
            u, v = project(centre[:3, 3][None], frame.intrinsics)[0]
            try:
                if np.isfinite(u) and np.isfinite(v):
                    click = click_to_world(u, v, frame.depth_m, frame.intrinsics, pose)
                    points = self._scene_points(0, float(u), float(v), click, label.class_id)[0]
            except InitError:
                pass  # the centre is off every object (moved by hand): all the frame's points
        result = refine_object(points, world_pose=label.world_pose, size_m=label.size_m,
                               class_id=label.class_id, model=model, plane=self.reconstruction.plane)
        self.store.update_object(object_id, world_pose=result.world_pose, size_m=result.size_m, status="refined")
        return result

    def export(self, out_dir: str | os.PathLike, *, split: str = "test", scene: int = 1, bop: bool = False,
               progress: Callable[[int, int], None] | None = None):
        """Export the labels (all objects but rejected ones) in the REAL275 layout; see ``export.export_real275``."""
        from .export import export_real275
        from .propagate import label_objects

        labels = self.store.labels
        objects = label_objects(labels, base_dir=self.project_dir)
        if not objects:
            raise NocsError(f"{self.project_dir}: no objects to export: add one first")
        return export_real275(out_dir, self.sequence, self.reconstruction.camera_to_world, objects, split=split,
                              scene=scene, labels=labels, bop=bop, progress=progress)

    def summary(self) -> dict:
        """The project's state, JSON-ready: frames, trajectory source and warnings, plane, objects."""
        rec = self.reconstruction
        labels = self.store.labels
        return {
            "project": str(self.project_dir),
            "frames": len(self.sequence),
            "single_frame": self.single_frame,
            "pose_source": rec.pose_source,
            "tracked_frames": int(np.count_nonzero(rec.quality.tracked)),
            "warnings": list(rec.warnings) + [f"no depth: {problem}" for _, problem in sorted(self.depth_problems.items())],
            "frames_without_depth": list(self.frames_without_depth),
            "support_plane": None if rec.plane is None else {"normal": np.round(rec.plane.normal, 4).tolist(),
                                                              "rms_mm": round(1000 * rec.plane.rms_m, 2)},
            "objects": [{"id": o.object_id, "class": class_name(o.class_id), "name": o.instance_name,
                         "status": o.status, "size_m": np.round(o.size_m, 4).tolist(),
                         "position_m": np.round(o.world_pose[:3, 3], 4).tolist(), "mesh": o.mesh_path}
                        for o in labels.objects.values()],
        }
