"""The annotation mode's GUI widgets: objects (add, edit, refine, status), review, history, export.

The panels only make the widgets (and the text they show); ``viewer.annotation_app.AnnotationApp``
wires them to the engine. Labels of buttons and inputs are stable (the browser tests find them by name).
"""

from __future__ import annotations

import numpy as np
import viser

from annotate.labels import FRAME_STATUSES, OBJECT_STATUSES
from annotate.quality import FrameQuality, ReviewReport
from nocs_studio.categories import CLASS_NAMES

NO_OBJECT = "(none)"
"""The object selector's entry when nothing is selected."""
OBJECT_CLASSES = tuple(CLASS_NAMES[1:])
"""Classes an object can have (class ids 1..6, in order)."""


class ObjectsPanel:
    """Adding objects (click, model) and editing the selected one (box inputs, refine, status, remove)."""

    def __init__(self, server: viser.ViserServer, *, model_available: bool):
        gui = server.gui
        with gui.add_folder("Objects"):
            self.message = gui.add_markdown("Choose a class, press **Add by click**, then click the object in 3D.")
            self.object_class = gui.add_dropdown("Class", OBJECT_CLASSES, initial_value=OBJECT_CLASSES[0])
            self.add_by_click = gui.add_button("Add by click", icon=viser.Icon.POINTER,
                                               hint="the next click in the 3D view adds the object under it")
            self.from_model = gui.add_button("Propose from model", icon=viser.Icon.WAND, visible=model_available,
                                             hint="run the checkpoint on this frame and add what it finds")
            self.selector = gui.add_dropdown("Object", (NO_OBJECT,), initial_value=NO_OBJECT)
            self.info = gui.add_markdown("")
            self.position = gui.add_vector3("Position (m)", initial_value=(0.0, 0.0, 0.0), step=0.001)
            self.yaw = gui.add_number("Yaw (deg)", initial_value=0.0, step=0.5,
                                      hint="heading about the up axis (Apply makes the box upright)")
            self.size = gui.add_vector3("Size (m)", initial_value=(0.1, 0.1, 0.1), min=(0.001, 0.001, 0.001),
                                        step=0.001, hint="the box's extents along its x, y (height), z")
            self.apply = gui.add_button("Apply box", hint="set the selected object's box from the inputs")
            self.frame_only = gui.add_checkbox("This frame only", initial_value=False,
                                               hint="box edits and the gizmo override the pose in this frame only")
            self.clear_override = gui.add_button("Clear frame override")
            self.refine = gui.add_button("Refine", icon=viser.Icon.TARGET,
                                         hint="ICP of the object's scan or class template against the scene")
            self.status = gui.add_dropdown("Object status", OBJECT_STATUSES, initial_value=OBJECT_STATUSES[0])
            self.remove = gui.add_button("Remove object", color="red")
        self.editing = (self.position, self.yaw, self.size, self.apply, self.frame_only, self.clear_override,
                        self.refine, self.status, self.remove)

    def show_box(self, position: np.ndarray, yaw_deg: float, size_m: np.ndarray) -> None:
        """Put a box's values into the inputs."""
        self.position.value = tuple(float(v) for v in np.round(position, 4))
        self.yaw.value = float(round(yaw_deg, 2))
        self.size.value = tuple(float(v) for v in np.round(size_m, 4))

    def set_editable(self, editable: bool) -> None:
        """Enable the selected object's widgets (disabled when nothing is selected)."""
        for handle in self.editing:
            handle.disabled = not editable


class ReviewPanel:
    """Frame scrubbing, the frame's review status and quality, the automatic review and the label overlays."""

    def __init__(self, server: viser.ViserServer, *, frame_count: int):
        gui = server.gui
        blank = np.zeros((8, 8, 3), np.uint8)
        with gui.add_folder("Review"):
            self.where = gui.add_markdown("")
            self.frame = gui.add_slider("Frame", min=0, max=max(1, frame_count - 1), step=1, initial_value=0,
                                        disabled=frame_count < 2)
            self.step = gui.add_button_group("Step", ("Prev", "Next"))
            self.status = gui.add_dropdown("Frame status", FRAME_STATUSES, initial_value=FRAME_STATUSES[0])
            self.quality = gui.add_markdown("")
            self.review_all = gui.add_button("Review all frames", icon=viser.Icon.CHECKLIST,
                                             hint="measure every frame's labels against its depth and flag bad "
                                                  "frames (one edit: Undo removes the flags)")
            self.review_progress = gui.add_progress_bar(0.0, visible=False)
            self.review_result = gui.add_markdown("")
            self.prev_flagged = gui.add_button("Previous flagged frame", icon=viser.Icon.PLAYER_TRACK_PREV)
            self.next_flagged = gui.add_button("Next flagged frame", icon=viser.Icon.PLAYER_TRACK_NEXT)
            self.labels = gui.add_image(blank, label="Labels: mask outlines and boxes", format="jpeg")
            self.nocs = gui.add_image(blank, label="Labels: NOCS map", format="png")

    def show_quality(self, quality: FrameQuality | None, names: dict[str, str]) -> None:
        """Show a frame's measured numbers per object (``names``: object id -> what to call it)."""
        self.quality.content = quality_text(quality, names)


def quality_text(quality: FrameQuality | None, names: dict[str, str]) -> str:
    """Markdown of a frame's measured quality: its flags, then one line per object showing in it."""
    if quality is None:
        return "No measurement of this frame."
    header = (f"**Measured** (depth on {100 * quality.valid_depth:.0f}% of pixels"
              + ("" if quality.tracked else ", camera pose predicted") + "): "
              + (f"flags **{', '.join(quality.flags)}**" if quality.flags else "no flag"))
    lines = []
    if not quality.objects:
        lines.append("- no labelled object shows in this frame")
    for q in quality.objects:
        name = names.get(q.object_id, q.object_id)
        if np.isfinite(q.depth_residual_mm):
            numbers = (f"residual {q.depth_residual_mm:.1f} mm, mask IoU {q.mask_iou:.2f}, "
                       f"reprojection {q.reprojection_px:.1f} px")
        else:  # too few pixels or no depth: the review does not judge it
            numbers = f"not judged ({q.pixels} px, depth on {100 * np.nan_to_num(q.depth_coverage):.0f}%)"
        if q.occluded_fraction > 0:
            numbers += f", {100 * q.occluded_fraction:.0f}% hidden"
        flags = f": **{', '.join(q.flags)}**" if q.flags else ": ok"
        lines.append(f"- {name}: {numbers}{flags}")
    return header + "\n\n" + "\n".join(lines)


def review_summary(report: ReviewReport) -> str:
    """Markdown of a review's result: how many frames are flagged, and how many frames carry each flag."""
    total, flagged = len(report.frames), report.flagged
    reviewed = f"Reviewed {total} frame{'' if total == 1 else 's'}"
    if not flagged:
        return f"{reviewed}: **no frame flagged**."
    counts: dict[str, int] = {}
    for frame in report.frames:
        for flag in frame.flags:
            counts[flag] = counts.get(flag, 0) + 1
    by_flag = ", ".join(f"{flag} {n}" for flag, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
    undo = " (Undo removes the flags)" if report.edits else ""
    return f"{reviewed}: **{len(flagged)} flagged** ({by_flag}){undo}."


class HistoryPanel:
    """Undo and redo (journaled: they survive a restart)."""

    def __init__(self, server: viser.ViserServer):
        gui = server.gui
        with gui.add_folder("History"):
            self.undo = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP, disabled=True)
            self.redo = gui.add_button("Redo", icon=viser.Icon.ARROW_FORWARD_UP, disabled=True)

    def set_state(self, *, can_undo: bool, can_redo: bool) -> None:
        """Enable the buttons that would change something."""
        self.undo.disabled = not can_undo
        self.redo.disabled = not can_redo


class ExportPanel:
    """Export of the labels in the REAL275 layout to a folder."""

    def __init__(self, server: viser.ViserServer, *, default_folder: str):
        gui = server.gui
        with gui.add_folder("Export"):
            self.folder = gui.add_text("Export folder", initial_value=default_folder,
                                       hint="replaced whole (written to a temporary folder, then renamed)")
            self.export = gui.add_button("Export", icon=viser.Icon.DOWNLOAD)
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.result = gui.add_markdown("")
