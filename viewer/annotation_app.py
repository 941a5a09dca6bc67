"""``AnnotationApp``: the viewer's annotation mode, the engine's actions (``annotate``) behind viser panels.

One server shows one ``annotate.AnnotationSession``. The actions are public methods (what the
buttons call, and what the tests drive without a browser); every edit goes through the session's
label store, whose change notifications redraw the panels, so an edit made in another process on
the same project (another server, the command line) shows here within ``poll_s``.

Initialisation: by a click (``Add by click``, then a click in 3D: the first depth point of the
shown frame along the click's ray is the pixel given to ``AnnotationSession.add_object_from_click``),
from the model (when a checkpoint was given and the engine has ``add_objects_from_model``), or by
hand (the gizmo, the box inputs). A box edit or gizmo drag with ``This frame only`` on overrides
the pose in the shown frame only.

Review: the Review panel shows the shown frame's quality (``annotate.quality.measure_frames``: depth
residual, mask IoU, reprojection error and flags per object), measured again whenever what it
depends on (poses, overrides, sizes, meshes) changed, so the numbers follow the edits.
``Review all frames`` runs ``annotate.quality.review_frames`` in a background thread (the flags go
into the project as one edit); ``Next`` / ``Previous flagged frame`` jump to the frames with flags.
"""

from __future__ import annotations

import functools
import os
import threading
from pathlib import Path

import numpy as np

from annotate.labels import Labels, ObjectLabel
from annotate.quality import FrameQuality, QualityThresholds, ReviewReport, measure_frames, review_frames
from annotate.session import AnnotationSession
from annotate.support_plane import view_target
from nocs_studio.categories import CLASS_NAMES, class_name
from nocs_studio.errors import NocsError

from .annotation_geometry import up_vector, upright_pose, yaw_of
from .annotation_overlays import FrameOverlay, OverlayRenderer
from .annotation_panels import (
    NO_OBJECT,
    OBJECT_CLASSES,
    ExportPanel,
    HistoryPanel,
    ObjectsPanel,
    ReviewPanel,
    review_summary,
)
from .annotation_scene import AnnotationScene
from .serve import local_url


def _reported(method):
    """A GUI callback that shows an engine error (bad click, bad edit, bad file) instead of raising it."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except NocsError as error:
            self.report(f"**error**: {error}")
            return None
    return wrapper


def _measured_key(labels: Labels, frame_id: str) -> tuple:
    """What a frame's measured quality depends on in the labels (not their flags, nor statuses but ``rejected``)."""
    return tuple((oid, label.class_id, label.status == "rejected", label.size_m.tobytes(), label.mesh_path,
                  label.pose_in_frame(frame_id).tobytes()) for oid, label in labels.objects.items())


def _flagged_frame_ids(labels: Labels) -> set[str]:
    """The frames with any flag in the project: on the frame's state or on an object's entry there."""
    flagged = {frame_id for frame_id, state in labels.frames.items() if state["flags"]}
    for label in labels.objects.values():
        flagged.update(frame_id for frame_id, entry in label.frames.items() if entry.flags)
    return flagged


def _percent_of(bar):
    """A ``progress(done, total)`` callback that moves a GUI progress bar (0-100)."""

    def progress(done: int, total: int) -> None:
        bar.value = 100.0 * done / max(1, total)

    return progress


class AnnotationApp:
    """The annotation mode of one sequence and project.

    Args:
        session: the open session (closed by ``stop``).
        host: interface to bind; 127.0.0.1 keeps the data on this machine.
        port: port (0 picks a free one; read ``port``).
        checkpoint: a model checkpoint for ``Propose from model`` (and the Retrain panel's base).
        device: the torch device the checkpoint runs on (``auto``: CUDA when available).
        export_dir: the export folder shown at start (default ``<project>/export``).
        poll_s: how often to look for other writers' edits on the project (0: never).
        point_budget: most points of the shown cloud.
        verbose: let viser print its banner.

    Attributes:
        server: the viser server.
        session: the session.
        frame_index: the frame shown.
        selected: the selected object's id, or None.
        armed: whether the next 3D click adds an object.
        overlay: the shown frame's label overlay.
        message: the last message shown to the user (errors start with ``**error**``).
        thresholds: the review's flag thresholds.
        last_review: the latest ``Review all frames`` result, or None.
    """

    def __init__(
        self,
        session: AnnotationSession,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        checkpoint: str | os.PathLike | None = None,
        device: str = "auto",
        export_dir: str | os.PathLike | None = None,
        poll_s: float = 0.5,
        point_budget: int = 60_000,
        verbose: bool = False,
    ):
        import viser

        self.session = session
        self.store = session.store
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.device = device
        self._predictor = None
        self.server = viser.ViserServer(host=host, port=port, label="NOCS Studio: annotation", verbose=verbose)
        self.server.gui.configure_theme(control_width="large")
        self._lock = threading.RLock()
        self._stopped = threading.Event()
        self.frame_index = 0
        self.selected: str | None = None
        self.armed = False
        self.message = ""
        self.overlay: FrameOverlay | None = None
        self._frame = None
        self._exporting = threading.Lock()
        self.last_export = None
        self.thresholds = QualityThresholds()
        self.last_review: ReviewReport | None = None
        self._reviewing = threading.Lock()
        self._review_thread: threading.Thread | None = None
        # frame index -> (what the measurement depended on, the measurement): scrubbing back is free
        self._measured: dict[int, tuple[tuple, FrameQuality]] = {}
        rec = session.reconstruction
        self.up = up_vector(None if rec.plane is None else rec.plane.normal, rec.camera_to_world)
        self._overlays = OverlayRenderer(base_dir=session.project_dir)

        gui = self.server.gui
        gui.add_markdown(f"**Annotating** `{Path(self.store.project_info().get('sequence') or '').name}` "
                         f"({len(session.sequence)} frames), project `{session.project_dir}`")
        self.objects = ObjectsPanel(self.server, model_available=self._model_available())
        self.review = ReviewPanel(self.server, frame_count=len(session.sequence))
        self.history = HistoryPanel(self.server)
        self.export_panel = ExportPanel(self.server, default_folder=os.fspath(
            export_dir if export_dir is not None else session.project_dir / "export"))
        self.retrain_panel = self._retrain_panel()
        self.scene = AnnotationScene(self.server, up=self.up, point_budget=point_budget)
        # start behind and above the first camera, looking where the scan looks (its frustum then shows small)
        target, first = view_target(rec.camera_to_world), rec.camera_to_world[0, :3, 3]
        distance = float(np.linalg.norm(target - first))
        self.scene.initial_view(first + 0.3 * (first - target) + 0.2 * distance * self.up, target)
        self._wire()
        self._unsubscribe = self.store.subscribe(lambda _seq, _op, _local: self._redraw())
        self.show_frame(0, force=True)
        self._poller = None
        if poll_s > 0:
            self._poller = threading.Thread(target=self._poll, args=(poll_s,), name="annotation-poll", daemon=True)
            self._poller.start()

    # -- wiring -----------------------------------------------------------------------------------

    def _wire(self) -> None:
        o, r, h, e = self.objects, self.review, self.history, self.export_panel
        o.add_by_click.on_click(lambda _e: self.arm_click())
        o.from_model.on_click(lambda _e: self.propose_from_model())
        o.selector.on_update(lambda _e: self.select(None if o.selector.value == NO_OBJECT
                                                    else str(o.selector.value).split(":")[0]))
        o.apply.on_click(lambda _e: self.apply_box(np.array(o.position.value), float(o.yaw.value),
                                                   np.array(o.size.value)))
        o.clear_override.on_click(lambda _e: self.clear_override())
        o.refine.on_click(lambda _e: self.refine())
        o.status.on_update(lambda _e: self.set_object_status(str(o.status.value)))
        o.remove.on_click(lambda _e: self.remove())
        r.frame.on_update(lambda _e: self.show_frame(int(r.frame.value)))
        r.step.on_click(lambda event: self.show_frame((self.frame_index + (-1 if event.target.value == "Prev" else 1))
                                                      % len(self.session.sequence)))
        r.status.on_update(lambda _e: self.set_frame_status(str(r.status.value)))
        r.review_all.on_click(lambda _e: self.start_review())
        r.next_flagged.on_click(lambda _e: self.jump_to_flagged(1))
        r.prev_flagged.on_click(lambda _e: self.jump_to_flagged(-1))
        h.undo.on_click(lambda _e: self.undo())
        h.redo.on_click(lambda _e: self.redo())
        e.export.on_click(lambda _e: self.export(str(e.folder.value)))

        @self.scene.on_click
        def _(origin, direction) -> None:
            self.click(origin, direction)

        @self.scene.on_gizmo
        def _(pose, phase) -> None:
            self.move_gizmo(pose, final=phase == "end")

    def _model_available(self) -> bool:
        return self.checkpoint is not None and hasattr(AnnotationSession, "add_objects_from_model")

    def _retrain_panel(self):
        """The Retrain panel, when the engine has a retraining job (``annotate.retrain.RetrainJob``)."""
        try:
            from annotate.retrain import RetrainJob  # noqa: F401
        except ImportError:
            return None
        from .annotation_retrain import RetrainPanel

        return RetrainPanel(self.server, app=self)

    # -- reading ----------------------------------------------------------------------------------

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return local_url(self.server)

    @property
    def frame_id(self) -> str:
        return self.session.sequence.frame_ids[self.frame_index]

    def selected_label(self) -> ObjectLabel | None:
        """The selected object's label (None when nothing is selected)."""
        return None if self.selected is None else self.store.labels.objects.get(self.selected)

    def pose_shown(self, label: ObjectLabel) -> np.ndarray:
        """An object's world pose in the shown frame (its override there, else its pose)."""
        return label.pose_in_frame(self.frame_id)

    def report(self, text: str) -> None:
        """Show a message in the Objects panel (and keep it in ``message``)."""
        self.message = text
        self.objects.message.content = text

    # -- frames and selection ---------------------------------------------------------------------

    def show_frame(self, index: int, *, force: bool = False) -> None:
        """Show frame ``index`` (moves the slider too)."""
        with self._lock:
            index = int(index) % len(self.session.sequence)
            if index == self.frame_index and not force:
                return
            self.frame_index = index
            if int(self.review.frame.value) != index:
                self.review.frame.value = index  # its callback finds the frame already shown
            frame = self.session.sequence[index]
            self._frame = frame
            self.scene.set_frame(frame.depth_m, frame.rgb, frame.intrinsics,
                                 self.session.reconstruction.camera_to_world[index])
            self._redraw()

    def select(self, object_id: str | None) -> None:
        """Select an object by id (None clears); its box goes into the inputs and the gizmo onto it."""
        with self._lock:
            if object_id is not None and object_id not in self.store.labels.objects:
                raise NocsError(f"no object {object_id!r} in the project")
            if object_id == self.selected:
                return
            self.selected = object_id
            self._redraw()

    def arm_click(self) -> None:
        """Make the next 3D click add an object of the chosen class."""
        self.armed = True
        self.report(f"click on the {self.objects.object_class.value} in the 3D view")

    @_reported
    def click(self, origin: np.ndarray, direction: np.ndarray) -> str | None:
        """A click's world ray: adds an object when armed, else selects the object whose box it hits.

        Returns:
            The added or selected object's id, or None.
        """
        with self._lock:
            pixel = self.scene.pick(origin, direction)
            if self.armed:
                if pixel is None:
                    self.report("**error**: the click hit no depth point of this frame: click on the object")
                    return None
                self.armed = False
                class_id = OBJECT_CLASSES.index(str(self.objects.object_class.value)) + 1
                return self.add_object_at(pixel[0], pixel[1], class_id=class_id)
            if pixel is None:
                return None
            hit = self._object_at(self._frame_point(pixel))
            if hit is not None:
                self.select(hit)
            return hit

    def _frame_point(self, pixel: tuple[float, float]) -> np.ndarray:
        from annotate.init_objects import click_to_world

        frame = self._frame
        return click_to_world(pixel[0], pixel[1], frame.depth_m, frame.intrinsics,
                              self.session.reconstruction.camera_to_world[self.frame_index])

    def _object_at(self, point: np.ndarray) -> str | None:
        """The object whose box (as shown in this frame, 10% margin) holds ``point``; the smallest if several."""
        best, best_volume = None, np.inf
        for oid, label in self.store.labels.objects.items():
            local = np.linalg.inv(self.pose_shown(label)) @ np.append(point, 1.0)
            if np.all(np.abs(local[:3]) <= 0.55 * label.size_m) and np.prod(label.size_m) < best_volume:
                best, best_volume = oid, float(np.prod(label.size_m))
        return best

    # -- edits --------------------------------------------------------------------------------------

    def add_object_at(self, u: float, v: float, *, class_id: int) -> str:
        """Add the object under pixel (u, v) of the shown frame (box, then ICP) and select it."""
        with self._lock:
            self.report(f"fitting a {class_name(class_id)} box and refining it...")
            object_id, result = self.session.add_object_from_click(self.frame_index, u, v, class_id=class_id)
            self.selected = object_id
            self._redraw()
            quality = "" if result is None else f": fitness {result.fitness:.2f}, rms {1000 * result.rmse_m:.1f} mm"
            warnings = "" if result is None or not result.warnings else "  \n" + "  \n".join(result.warnings)
            self.report(f"added {object_id} ({class_name(class_id)}){quality}{warnings}")
            return object_id

    def _require_selected(self) -> ObjectLabel:
        label = self.selected_label()
        if label is None:
            raise NocsError("select an object first")
        return label

    @_reported
    def refine(self) -> None:
        """Refine the selected object (ICP from its current box); its status becomes ``refined``."""
        with self._lock:
            label = self._require_selected()
            result = self.session.refine(label.object_id)
            self.report(f"refined {label.object_id}: fitness {result.fitness:.2f}, rms {1000 * result.rmse_m:.1f} mm")

    def _set_pose(self, label: ObjectLabel, pose: np.ndarray, size_m: np.ndarray | None = None) -> None:
        """Give the selected object a pose (this frame's override when ``This frame only``) and a size, as one edit."""
        ops = []
        if bool(self.objects.frame_only.value):
            entry = label.frames.get(self.frame_id)
            value = {"rotation": pose[:3, :3], "translation": pose[:3, 3],
                     "flags": list(entry.flags) if entry else [], "status": entry.status if entry else "unreviewed"}
            ops.append({"op": "set_object_frame", "id": label.object_id, "frame": self.frame_id, "value": value})
            if size_m is not None and not np.allclose(size_m, label.size_m):
                ops.append({"op": "update_object", "id": label.object_id, "fields": {"size_m": size_m}})
        else:
            fields = {"rotation": pose[:3, :3], "translation": pose[:3, 3]}
            if size_m is not None:
                fields["size_m"] = size_m
            ops.append({"op": "update_object", "id": label.object_id, "fields": fields})
        self.store.apply(ops[0] if len(ops) == 1 else {"op": "batch", "ops": ops})

    @_reported
    def apply_box(self, position: np.ndarray, yaw_deg: float, size_m: np.ndarray) -> None:
        """Set the selected object's box by hand: upright at ``position`` (world, m), heading ``yaw_deg``, ``size_m``."""
        with self._lock:
            label = self._require_selected()
            size_m = np.asarray(size_m, dtype=np.float64)
            if size_m.shape != (3,) or not np.all(size_m > 0):
                raise NocsError(f"the size must be three positive numbers, got {size_m.tolist()}")
            self._set_pose(label, upright_pose(position, np.deg2rad(yaw_deg), self.up), size_m)

    def move_gizmo(self, pose: np.ndarray, *, final: bool) -> None:
        """The gizmo moved the selected box to ``pose``: follow it live, and save it when the drag ends."""
        with self._lock:
            label = self.selected_label()
            if label is None:
                return
            if not final:
                self.scene.set_boxes(self._boxes(moving=(label.object_id, pose)))
                return
            try:
                self._set_pose(label, pose)
            except NocsError as error:
                self.report(f"**error**: {error}")
                self._redraw()

    @_reported
    def clear_override(self) -> None:
        """Remove the selected object's pose override in the shown frame."""
        with self._lock:
            label = self._require_selected()
            entry = label.frames.get(self.frame_id)
            if entry is None or entry.world_pose is None:
                raise NocsError(f"{label.object_id} has no override in frame {self.frame_id}")
            if entry.flags or entry.status != "unreviewed":  # keep the review state, drop the pose
                self.store.set_object_frame(label.object_id, self.frame_id, flags=entry.flags, status=entry.status)
            else:
                self.store.clear_object_frame(label.object_id, self.frame_id)

    @_reported
    def set_object_status(self, status: str) -> None:
        """Set the selected object's status (``annotate.labels.OBJECT_STATUSES``)."""
        with self._lock:
            label = self.selected_label()
            if label is None or label.status == status:
                return  # also the echo of the dropdown being set from the labels
            self.store.update_object(label.object_id, status=status)

    @_reported
    def set_frame_status(self, status: str) -> None:
        """Set the shown frame's review status (``annotate.labels.FRAME_STATUSES``), keeping its flags."""
        with self._lock:
            current = self.store.labels.frames.get(self.frame_id, {"status": "unreviewed", "flags": ()})
            if current["status"] == status:
                return
            self.store.set_frame_status(self.frame_id, status=status, flags=tuple(current["flags"]))

    @_reported
    def remove(self) -> None:
        """Delete the selected object (undo restores it)."""
        with self._lock:
            label = self._require_selected()
            self.store.remove_object(label.object_id)
            self.report(f"removed {label.object_id} (Undo restores it)")

    @_reported
    def undo(self) -> None:
        """Undo the latest edit (of any writer on the project)."""
        with self._lock:
            self.store.undo()

    @_reported
    def redo(self) -> None:
        """Redo the latest undone edit."""
        with self._lock:
            self.store.redo()

    def set_checkpoint(self, path: str | os.PathLike) -> None:
        """Use another checkpoint for ``Propose from model`` (and as the next retraining's base)."""
        with self._lock:
            self.checkpoint = Path(path)
            self._predictor = None  # loaded again on the next proposal
            self.objects.from_model.visible = self._model_available()

    def _loaded_predictor(self):
        if self._predictor is None:
            from nocs_studio.pipeline import Predictor

            self._predictor = Predictor.load(self.checkpoint, device=self.device)
        return self._predictor

    @_reported
    def propose_from_model(self, *, min_score: float = 0.5) -> list[str] | None:
        """Add the checkpoint's detections on the shown frame as draft objects (engine: ``add_objects_from_model``)."""
        if not self._model_available():
            raise NocsError("no model: start with --model CHECKPOINT")
        with self._lock:
            self.report("running the model on this frame...")
            added = self.session.add_objects_from_model(self._loaded_predictor(), self.frame_index,
                                                        min_score=min_score)
            if added:
                self.selected = added[0]
                self._redraw()
            self.report(f"the model proposed {len(added)} new object(s)" + (f": {', '.join(added)}" if added else
                                                                             " (duplicates of labelled ones are skipped)"))
            return added

    @_reported
    def export(self, folder: str | os.PathLike):
        """Export the labels to ``folder`` (REAL275 layout, replaced whole); returns the ``ExportSummary``."""
        panel = self.export_panel
        if not str(folder).strip():
            raise NocsError("give an export folder")
        if not self._exporting.acquire(blocking=False):
            raise NocsError("an export is already running")
        try:
            panel.export.disabled = True
            panel.progress.value, panel.progress.visible = 0.0, True
            panel.result.content = f"exporting to `{folder}`..."

            progress = _percent_of(panel.progress)

            try:
                summary = self.session.export(Path(folder).expanduser(), progress=progress)
            except NocsError as error:
                panel.result.content = f"**error**: {error}"
                raise
            self.last_export = summary
            panel.result.content = f"exported {summary.frames} frames, {summary.objects} objects to `{summary.root}`"
            return summary
        finally:
            panel.progress.visible = False
            panel.export.disabled = False
            self._exporting.release()

    # -- review -------------------------------------------------------------------------------------

    def frame_quality(self, index: int | None = None) -> FrameQuality:
        """A frame's (default: the shown one's) quality under the current labels; measured unless already known.

        Raises:
            DataError: an object's mesh is unreadable.
        """
        with self._lock:
            index = self.frame_index if index is None else int(index)
            frame_id = self.session.sequence.frame_ids[index]
            key = _measured_key(self.store.labels, frame_id)
            known = self._measured.get(index)
            if known is not None and known[0] == key:
                return known[1]
            quality = measure_frames(self.session, frames=[index], thresholds=self.thresholds)[0]
            # another writer's edit can arrive while measuring: keep only what matches the labels
            if _measured_key(self.store.labels, frame_id) == key:
                self._measured[index] = (key, quality)
            return quality

    def _show_quality(self, labels: Labels) -> None:
        try:
            quality = self.frame_quality()
        except NocsError as error:
            self.review.quality.content = f"**error**: {error}"
            return
        names = {oid: f"{oid} {class_name(label.class_id)}" for oid, label in labels.objects.items()}
        self.review.show_quality(quality, names)

    @_reported
    def review_all_frames(self) -> ReviewReport | None:
        """Review every frame now, in this thread (what ``Review all frames`` runs in the background).

        Measures the labels in every frame, stores the flags (one journaled edit: one undo step) and
        shows the summary. The app's lock is not held while measuring, so the UI stays usable.
        """
        if not self._reviewing.acquire(blocking=False):
            raise NocsError("a review is already running")
        return self._review_holding_lock()

    def start_review(self) -> threading.Thread | None:
        """``Review all frames``: run the review in a background thread (returned; None when one is running)."""
        if not self._reviewing.acquire(blocking=False):
            self.report("**error**: a review is already running")
            return None
        thread = threading.Thread(target=self._review_in_background, name="annotation-review", daemon=True)
        self._review_thread = thread
        thread.start()
        return thread

    def _review_in_background(self) -> None:
        try:
            self._review_holding_lock()
        except NocsError as error:
            self.report(f"**error**: {error}")
        except Exception as error:  # a bug: say so in the panel, and let the thread print the traceback
            self.review.review_result.content = f"**error**: the review failed ({type(error).__name__}: {error})"
            raise

    def _review_holding_lock(self) -> ReviewReport:
        """The review proper; the caller acquired ``_reviewing``, released here."""
        panel = self.review
        try:
            panel.review_all.disabled = True
            panel.review_progress.value, panel.review_progress.visible = 0.0, True
            panel.review_result.content = f"reviewing {len(self.session.sequence)} frames..."

            progress = _percent_of(panel.review_progress)

            before = self.store.labels
            try:
                report = review_frames(self.session, thresholds=self.thresholds, write=True, progress=progress)
            except NocsError as error:
                panel.review_result.content = f"**error**: {error}"
                raise
            with self._lock:
                after = self.store.labels
                for quality in report.frames:
                    key = _measured_key(before, quality.frame_id)
                    if key == _measured_key(after, quality.frame_id):  # not edited while the review ran
                        self._measured[quality.index] = (key, quality)
                self.last_review = report
                panel.review_result.content = review_summary(report)
                self._show_quality(after)
            return report
        finally:
            panel.review_progress.visible = False
            panel.review_all.disabled = False
            self._reviewing.release()

    def jump_to_flagged(self, step: int = 1) -> int | None:
        """Show the next (``step`` 1) or previous (-1) frame with flags in the project, wrapping around.

        Returns:
            The frame shown, or None when no frame has a flag.
        """
        with self._lock:
            flagged = _flagged_frame_ids(self.store.labels)
            ids = self.session.sequence.frame_ids
            count = len(ids)
            for k in range(1, count + 1):
                index = (self.frame_index + (1 if step > 0 else -1) * k) % count
                if ids[index] in flagged:
                    self.show_frame(index)
                    return index
            self.report("no frame has a flag (run **Review all frames**)")
            return None

    # -- other writers ------------------------------------------------------------------------------

    def poll_remote(self) -> int:
        """Apply the edits other writers made on the project since the last look; returns how many."""
        with self._lock:
            if not self.store.has_news():
                return 0
            return self.store.refresh()  # its notifications redraw

    def _poll(self, period_s: float) -> None:
        while not self._stopped.wait(period_s):
            try:
                self.poll_remote()
            except NocsError as error:  # a damaged journal: say so, keep serving
                self.report(f"**error**: {error}")

    # -- drawing ------------------------------------------------------------------------------------

    def _boxes(self, *, moving: tuple[str, np.ndarray] | None = None) -> list:
        boxes = []
        for oid, label in self.store.labels.objects.items():
            if label.status == "rejected" and oid != self.selected:
                continue
            pose = moving[1] if moving is not None and moving[0] == oid else self.pose_shown(label)
            boxes.append((pose, label.size_m, label.class_id, oid == self.selected))
        return boxes

    def _redraw(self) -> None:
        """Draw everything that depends on the labels, the frame and the selection."""
        with self._lock:
            labels = self.store.labels
            if self.selected is not None and self.selected not in labels.objects:
                self.selected = None
            o = self.objects
            options = [NO_OBJECT] + [f"{oid}: {class_name(lab.class_id)}" for oid, lab in labels.objects.items()]
            chosen = NO_OBJECT if self.selected is None else next(x for x in options if x.split(":")[0] == self.selected)
            if tuple(o.selector.options) != tuple(options):
                o.selector.options = options
            if o.selector.value != chosen:
                o.selector.value = chosen
            self.scene.set_boxes(self._boxes())
            frame = self._frame
            camera_to_world = self.session.reconstruction.camera_to_world[self.frame_index]
            self.overlay = self._overlays.render(frame, self.frame_id, camera_to_world, labels, selected=self.selected)
            self.review.labels.image = self.overlay.rgb
            self.review.nocs.image = self.overlay.nocs
            label = labels.objects.get(self.selected) if self.selected is not None else None
            o.set_editable(label is not None)
            if label is None:
                self.scene.set_gizmo(None)
                o.info.content = f"{len(labels.objects)} object(s); select one to edit it"
            else:
                pose = self.pose_shown(label)
                o.show_box(pose[:3, 3], np.rad2deg(yaw_of(pose[:3, :3], self.up)), label.size_m)
                if o.status.value != label.status:
                    o.status.value = label.status
                self.scene.set_gizmo(pose, scale=float(max(0.08, 1.5 * label.size_m.max())))
                entry = label.frames.get(self.frame_id)
                override = entry is not None and entry.world_pose is not None
                o.info.content = (f"**{label.object_id}** {CLASS_NAMES[label.class_id]} "
                                  f"`{label.instance_name or '-'}`, {label.status}; "
                                  f"{self.overlay.pixels(label.object_id)} px in this frame"
                                  + ("; **pose overridden in this frame**" if override else ""))
            state = labels.frames.get(self.frame_id, {"status": "unreviewed", "flags": ()})
            if self.review.status.value != state["status"]:
                self.review.status.value = state["status"]
            flags = f", flags: {', '.join(state['flags'])}" if state["flags"] else ""
            self.review.where.content = (f"Frame {self.frame_index + 1}/{len(self.session.sequence)} "
                                         f"`{self.frame_id}`: {state['status']}{flags}")
            self._show_quality(labels)
            self.history.set_state(can_undo=self.store.can_undo, can_redo=self.store.can_redo)

    def stop(self) -> None:
        """Stop polling, the retrain job's watcher and the server (frees the port), and close the session."""
        self._stopped.set()
        if self._poller is not None:
            self._poller.join(timeout=5)
        if self._review_thread is not None:  # a review writes its flags into the store: let it finish
            self._review_thread.join(timeout=120)
        if self.retrain_panel is not None:
            self.retrain_panel.stop()
        self._unsubscribe()
        self.server.stop()
        self.session.close()
