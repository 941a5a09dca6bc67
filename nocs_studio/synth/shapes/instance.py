"""``ShapeInstance``: one object model canonicalised to the NOCS frame, with its metric scale."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import trimesh

from ...categories import CLASS_NAMES
from .normals import crease_normals
from .parts import Part


@dataclass(frozen=True)
class ShapeInstance:
    """An object model in NOCS - 0.5 coordinates (the frame ``ObjectPose`` maps to the camera).

    The tight bounding box is centred at the origin with diagonal 1, so ``mesh.vertices + 0.5`` are
    the per-vertex NOCS coordinates and ``scale_m * mesh.vertices`` is the object in metres.

    Attributes:
        class_id: NOCS class id (0 for a distractor).
        instance_id: the model's id within its family (decides its shape and its split).
        name: the family: a category name, or the distractor kind (``"torus"``).
        mesh: closed triangle mesh (parts may overlap, see ``parts``), NOCS - 0.5 units.
        scale_m: the bounding-box diagonal in metres (the pose's scale).
        extents: (3,) NOCS box extents (norm 1).
        split: ``"train"``, ``"val"`` or ``"test"``.
        part_names: the names of the parts, indexed by ``face_parts``.
        face_parts: (F,) uint8 index into ``part_names`` per face.
    """

    class_id: int
    instance_id: int
    name: str
    mesh: trimesh.Trimesh
    scale_m: float
    extents: np.ndarray
    split: str
    part_names: tuple[str, ...]
    face_parts: np.ndarray
    _nocs: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        nocs = np.asarray(self.mesh.vertices, dtype=np.float64) + 0.5
        nocs.setflags(write=False)
        object.__setattr__(self, "_nocs", nocs)

    @property
    def model_id(self) -> str:
        """A stable model name, e.g. ``mug_00012`` (the meta file's model id)."""
        return f"{self.name}_{self.instance_id:05d}"

    @property
    def nocs_vertices(self) -> np.ndarray:
        """(V, 3) per-vertex NOCS coordinates in [0, 1] (read-only)."""
        return self._nocs

    @cached_property
    def corner_normals(self) -> np.ndarray:
        """(F, 3, 3) shading normals per face corner in the NOCS frame (creases kept sharp)."""
        normals = crease_normals(self.mesh.vertices, self.mesh.faces).astype(np.float32)
        normals.setflags(write=False)
        return normals

    def part_faces(self, name: str) -> np.ndarray:
        """(F,) bool: the faces of the part ``name`` (all False if the shape has no such part)."""
        if name not in self.part_names:
            return np.zeros(len(self.face_parts), dtype=bool)
        return self.face_parts == self.part_names.index(name)

    def metric_vertices(self) -> np.ndarray:
        """(V, 3) vertices in metres, centred at the bounding-box centre."""
        return self.scale_m * np.asarray(self.mesh.vertices, dtype=np.float64)


def canonicalise(
    parts: list[Part], *, class_id: int, instance_id: int, name: str, split: str
) -> ShapeInstance:
    """Assemble metric parts (already y up, symmetry-breaking parts in their NOCS directions).

    Centres the tight bounding box at the origin and scales its diagonal to 1.
    """
    if class_id < 0 or class_id >= len(CLASS_NAMES):
        raise ValueError(f"unknown class id {class_id}")
    vertices, faces, names = [], [], []
    offset = 0
    for part in parts:
        vertices.append(part.vertices)
        faces.append(part.faces + offset)
        names.append(part.face_names)
        offset += len(part.vertices)
    vertices = np.vstack(vertices)
    faces = np.vstack(faces)
    names = np.concatenate(names)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    diagonal = float(np.linalg.norm(hi - lo))
    nocs = (vertices - (lo + hi) / 2.0) / diagonal
    part_names = tuple(dict.fromkeys(names.tolist()))
    index = {n: i for i, n in enumerate(part_names)}
    face_parts = np.array([index[n] for n in names], dtype=np.uint8)
    face_parts.setflags(write=False)
    extents = (hi - lo) / diagonal
    extents.setflags(write=False)
    # process=False: parts stay separate closed components (merging touching vertices would join
    # them along shared edges and break the per-part watertightness)
    mesh = trimesh.Trimesh(nocs, faces, process=False)
    return ShapeInstance(
        class_id=class_id,
        instance_id=instance_id,
        name=name,
        mesh=mesh,
        scale_m=diagonal,
        extents=extents,
        split=split,
        part_names=part_names,
        face_parts=face_parts,
    )
