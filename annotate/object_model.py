"""The model an object is refined and rendered with: its scan (a mesh file) or a category template.

Both become a ``ShapeInstance`` (the CAMERA engine's model type: NOCS - 0.5 vertices, metric scale),
so the engine's renderer and the label renderer treat them alike:

- a scan, like the public real models: metric, canonical orientation (y up), centred at its
  bounding box. A scan in millimetres or centimetres (its extent 1000x or 100x the object's box)
  is rescaled with a warning; one that fits no unit is refused with a ``DataError`` naming the file;
- a template: the CAMERA engine's procedural shape of the class, stretched to the box's extents
  (a mug part by part: its round body's diameter is the box's depth, its handle takes the rest of
  the box's width; a laptop's lid angle can be chosen, as the lid's opening varies per instance).

A mug's handle faces (for per-frame handle visibility) are the template's handle part; on a scan,
which has no parts, they are the faces beyond the body's radius along +x (the handle's side by the
canonical convention).
"""

from __future__ import annotations


import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from nocs_studio.categories import LAPTOP, MUG, class_name
from nocs_studio.errors import DataError

if TYPE_CHECKING:
    from nocs_studio.synth.shapes import ShapeInstance

UNIT_FACTORS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
"""Units a scan may come in, and their size in metres."""

SIZE_RATIO_TOLERANCE = 1.6
"""A scan fits a unit when its largest extent, in that unit, is within this factor of the box's."""

TEMPLATE_INSTANCE = 0
"""The CAMERA engine's train-split instance used as every class's template."""


@dataclass(frozen=True)
class ObjectModel:
    """An object's model, ready to refine and render.

    Attributes:
        shape: the model as a ``ShapeInstance`` (NOCS - 0.5 vertices, ``scale_m`` its diagonal).
        size_m: (3,) the model's metric bounding-box extents.
        source: the mesh file, or ``"template:<class>"``.
        warnings: what was corrected while loading (units, centring).
    """

    shape: ShapeInstance
    size_m: np.ndarray
    source: str
    warnings: tuple[str, ...] = ()

    @property
    def is_scan(self) -> bool:
        """Whether the model is a given mesh (its size is known) rather than a stretched template."""
        return not self.source.startswith("template:")

    def metric_vertices(self) -> np.ndarray:
        """(V, 3) vertices in metres, in the object's frame (centred at its box)."""
        return self.shape.metric_vertices()

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) triangles."""
        return np.asarray(self.shape.mesh.faces)


def _shape_from_metric(vertices: np.ndarray, faces: np.ndarray, *, class_id: int, name: str,
                       part_names: tuple[str, ...], face_parts: np.ndarray):
    """A ``ShapeInstance`` of a metric mesh centred at its box (NOCS = vertices / diagonal + 0.5)."""
    import trimesh

    from nocs_studio.synth.shapes import ShapeInstance

    extents = vertices.max(axis=0) - vertices.min(axis=0)
    diagonal = float(np.linalg.norm(extents))
    mesh = trimesh.Trimesh(vertices / diagonal, faces, process=False)
    return ShapeInstance(class_id=class_id, instance_id=0, name=name, mesh=mesh, scale_m=diagonal,
                         extents=extents / diagonal, split="test", part_names=part_names,
                         face_parts=np.asarray(face_parts, dtype=np.uint8))


def _mug_handle_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) bool: faces of a canonical mug beyond its body's radius on the +x side (the handle)."""
    body_radius = np.abs(vertices[:, 2]).max()  # the handle lies in the x-y plane: z spans the body only
    centroids = vertices[faces].mean(axis=1)
    return centroids[:, 0] > 1.02 * body_radius


def load_scan(path: str | os.PathLike, *, class_id: int, expected_size_m: np.ndarray | None = None) -> ObjectModel:
    """Load an instance's scan (OBJ/PLY/... through trimesh) as a metric, box-centred model.

    Args:
        path: the mesh file.
        class_id: the object's class.
        expected_size_m: (3,) the object's box as measured in the scene (click initialisation);
            with it the mesh's units are checked and millimetres / centimetres corrected.

    Raises:
        DataError: naming the file: unreadable, empty, or an extent that fits no unit.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise DataError(path, "mesh file not found")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as error:  # trimesh raises many kinds for a bad file
        raise DataError(path, f"cannot read the mesh ({error})") from error
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(vertices) < 4 or len(faces) == 0 or not np.all(np.isfinite(vertices)):
        raise DataError(path, "the mesh has no usable triangles")
    warnings: list[str] = []
    if expected_size_m is not None:
        expected = float(np.max(expected_size_m))
        largest = float(np.ptp(vertices, axis=0).max())
        fits = {unit: factor for unit, factor in UNIT_FACTORS.items()
                if 1 / SIZE_RATIO_TOLERANCE < largest * factor / expected < SIZE_RATIO_TOLERANCE}
        if not fits:
            raise DataError(path, f"the mesh is {largest:.4g} units across but the object measures "
                                  f"{expected:.3f} m: not in metres, centimetres or millimetres (wrong mesh or units)")
        unit = min(fits, key=lambda u: abs(np.log(largest * fits[u] / expected)))
        if unit != "m":
            warnings.append(f"{path}: mesh is in {unit} ({largest:.4g} across for a {expected:.3f} m object): "
                            f"scaled by {fits[unit]:g}")
            vertices = vertices * fits[unit]
    centre = (vertices.max(axis=0) + vertices.min(axis=0)) / 2
    if np.linalg.norm(centre) > 1e-3 * np.linalg.norm(np.ptp(vertices, axis=0)):
        warnings.append(f"{path}: mesh was not centred at its bounding box (offset {np.round(centre, 4).tolist()} m): recentred")
    vertices = vertices - centre
    if class_id == MUG:
        handle = _mug_handle_faces(vertices, faces)
        part_names, face_parts = ("body", "handle"), handle.astype(np.uint8)
    else:
        part_names, face_parts = ("body",), np.zeros(len(faces), dtype=np.uint8)
    shape = _shape_from_metric(vertices, faces, class_id=class_id, name=path.stem, part_names=part_names,
                               face_parts=face_parts)
    return ObjectModel(shape, np.ptp(vertices, axis=0), str(path), tuple(warnings))


def _template_shape(class_id: int, lid_angle_deg: float | None = None):
    """The class's template instance (``make_shape`` caches it: building it takes seconds).

    ``lid_angle_deg`` builds the laptop template with that angle between its base and lid: the
    lid's opening is the instance's pose of a joint, not its shape, so refinement fits it.
    """
    from nocs_studio.synth.shapes import make_shape, nth_instance_id

    options = {"hinge_angle_deg": float(lid_angle_deg)} if lid_angle_deg is not None and class_id == LAPTOP else {}
    return make_shape(class_id, nth_instance_id("train", TEMPLATE_INSTANCE), **options)


def _stretch_mug(vertices: np.ndarray, handle: np.ndarray, size_m: np.ndarray) -> np.ndarray | None:
    """A mug template's metric vertices fitted to a box part by part, or None when the box has no room for a handle.

    Stretching the whole mug to the box would keep the template's ratio of handle reach to body
    diameter, which varies between mugs (measured: a 120 mm box is 78% body on the template, 69%
    on a generated mug, so a template fitted to the body came out 13% short along x). The body is
    round, so its diameter is the box's z extent; the handle reaches out along +x over the rest of
    the box's x extent (its roots, inside the wall, follow the body).

    Args:
        vertices: (V, 3) the template's metric vertices, box-centred.
        handle: (V,) bool: the handle's vertices.
        size_m: (3,) the box to fit.
    """
    body = vertices[~handle]
    lo, hi = body.min(axis=0), body.max(axis=0)
    diameter, reach = float(size_m[2]), float(size_m[0] - size_m[2])
    template_reach = float(vertices[:, 0].max() - hi[0])
    if reach <= 0 or template_reach <= 0:
        return None
    centre = (lo + hi) / 2
    k = diameter / (hi[2] - lo[2])
    out = np.empty_like(vertices)
    out[:, [0, 2]] = (vertices[:, [0, 2]] - centre[[0, 2]]) * k
    beyond = vertices[:, 0] > hi[0]
    out[beyond, 0] = (hi[0] - centre[0]) * k + (vertices[beyond, 0] - hi[0]) * reach / template_reach
    y_lo, y_hi = vertices[:, 1].min(), vertices[:, 1].max()
    out[:, 1] = (vertices[:, 1] - (y_lo + y_hi) / 2) * size_m[1] / (y_hi - y_lo)
    out[:, 0] -= (out[:, 0].max() + out[:, 0].min()) / 2
    return out


def category_template(class_id: int, size_m: np.ndarray, *, lid_angle_deg: float | None = None) -> ObjectModel:
    """The class's procedural template fitted to a box of ``size_m`` (3,) metric extents.

    Stretched as a whole, except a mug: its body and handle are fitted separately (``_stretch_mug``).

    Args:
        class_id: the object's class.
        size_m: (3,) the box.
        lid_angle_deg: a laptop's lid angle (degrees between base and lid); None: the template's own.
    """
    base = _template_shape(int(class_id), lid_angle_deg)
    size_m = np.asarray(size_m, dtype=np.float64)
    faces = np.asarray(base.mesh.faces)
    vertices = None
    if int(class_id) == MUG and base.part_faces("handle").any():
        handle = np.zeros(len(base.mesh.vertices), dtype=bool)
        handle[faces[base.part_faces("handle")].ravel()] = True
        vertices = _stretch_mug(base.metric_vertices(), handle, size_m)
    if vertices is None:
        vertices = np.asarray(base.mesh.vertices) / np.asarray(base.extents) * size_m
    name = f"template_{class_name(class_id)}"
    shape = _shape_from_metric(vertices, faces, class_id=class_id, name=name, part_names=base.part_names,
                               face_parts=base.face_parts)
    source = f"template:{class_name(class_id)}"
    return ObjectModel(shape, np.ptp(vertices, axis=0), source)
