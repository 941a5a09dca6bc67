"""Importing mesh files as ``ShapeInstance``s: the user's own models or the public ``obj_models``.

Every source has a small convention (``MESH_SOURCES``): the axis remap into the NOCS frame
(y up), whether it mirrors, and the file unit. The imported mesh is then canonicalised like the
procedural shapes (bounding box centred, diagonal 1) and gets per-vertex NOCS coordinates.

- ``y-up-m``: y up, metres (glTF's convention; most OBJ/PLY exports from y-up tools);
- ``z-up-m``: z up, metres (scans, CAD and Blender-style exports): (x, y, z) -> (x, z, -y);
- ``shapenet``: the public CAMERA ``obj_models/{train,val}/<synset>/<model_id>/model.obj``
  (ShapeNet): z-flipped relative to the renderer (NOCS_FORMAT.md), so z -> -z (a mirror: the
  faces are re-wound), no metric size: the scale is drawn from the category's size range;
- ``real``: the public ``obj_models/real_{train,test}/<name>.obj``: metres, already canonical.

Symmetry-breaking parts must already point the NOCS way (mug handle +x, camera lens +z, laptop
hinge at -z; see ``nocs_studio.categories``): the public models do, and the remap only fixes axes.
Each model's split (train/val/test, 8:1:1) and instance id follow from a hash of its name, so
they are the same on every machine.
"""

from __future__ import annotations

import os
import re
import zlib
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from ...categories import CLASS_IDS, CLASS_NAMES, MUG
from ...errors import DataError
from .catalog import DIAGONAL_RANGES_M, SHAPE_STREAM, split_of
from .instance import ShapeInstance, canonicalise
from .parts import Part

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")
SHAPENET_SYNSETS: dict[str, int] = {
    "02876657": CLASS_IDS["bottle"],
    "02880940": CLASS_IDS["bowl"],
    "02942699": CLASS_IDS["camera"],
    "02946921": CLASS_IDS["can"],
    "03642806": CLASS_IDS["laptop"],
    "03797390": CLASS_IDS["mug"],
}
"""ShapeNet synset id -> NOCS class id (the six categories of the public data)."""
PLAUSIBLE_DIAGONAL_M = (0.02, 2.0)
"""Sizes a library's meshes may have; outside them the file's unit is almost surely not metres."""
_REAL_NAME = re.compile(r"^(bottle|bowl|camera|can|laptop|mug)", re.IGNORECASE)
_SAFE_NAME = re.compile(r"[^A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class MeshSource:
    """How the files of one source map into the NOCS frame.

    Attributes:
        name: the source's name in ``MESH_SOURCES``.
        axes: (3, 3) matrix taking file coordinates to NOCS-frame (y up) coordinates; a
            reflection (determinant -1) is allowed and re-winds the faces.
        unit_m: metres per file unit, or None when the files carry no metric size (the scale
            is then drawn from the category's ``DIAGONAL_RANGES_M``).
    """

    name: str
    axes: tuple[tuple[float, float, float], ...]
    unit_m: float | None


MESH_SOURCES: dict[str, MeshSource] = {
    "y-up-m": MeshSource("y-up-m", ((1, 0, 0), (0, 1, 0), (0, 0, 1)), 1.0),
    "z-up-m": MeshSource("z-up-m", ((1, 0, 0), (0, 0, 1), (0, -1, 0)), 1.0),
    "shapenet": MeshSource("shapenet", ((1, 0, 0), (0, 1, 0), (0, 0, -1)), None),
    "real": MeshSource("real", ((1, 0, 0), (0, 1, 0), (0, 0, 1)), 1.0),
}


def load_mesh_file(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of a mesh file; a GLB scene is flattened.

    Raises:
        DataError: missing or empty file, not a mesh, no triangles, non-finite or flat geometry.
    """
    import trimesh

    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except OSError as exc:
        raise DataError(path, f"cannot read file ({exc.strerror or exc})") from None
    if size == 0:
        raise DataError(path, "empty file (no mesh)")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for a file that is not what it says
        raise DataError(path, f"not a readable mesh ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no detail'})") from None
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    if len(faces) == 0:
        raise DataError(path, "not a mesh: it holds no triangles")
    if not np.all(np.isfinite(vertices)):
        raise DataError(path, "mesh has non-finite vertex coordinates")
    used = vertices[np.unique(faces)]
    if np.count_nonzero(np.ptp(used, axis=0) > 0) < 2:
        raise DataError(path, "mesh is degenerate (its triangles span no area)")
    return vertices, faces


def mug_handle_parts(vertices: np.ndarray, faces: np.ndarray, *, margin: float = 0.05) -> np.ndarray:
    """(F,) part names of a canonical mug (y up, handle towards +x): ``"handle"`` or ``"body"``.

    The body is round about a vertical axis: its radius is half the z extent (the handle does
    not widen it), its axis that far in from the -x side. Faces on the +x side whose centre lies
    more than ``margin`` of the radius outside it are the handle, which the renderer needs to
    tell whether the handle shows (the mug is symmetric for evaluation when it does not).
    """
    centres = vertices[faces].mean(axis=1)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    radius = (hi[2] - lo[2]) / 2.0
    axis_x, axis_z = lo[0] + radius, (hi[2] + lo[2]) / 2.0
    distance = np.hypot(centres[:, 0] - axis_x, centres[:, 2] - axis_z)
    handle = (centres[:, 0] > axis_x) & (distance > (1.0 + margin) * radius)
    return np.where(handle, "handle", "body").astype(object)


def _model_name(path: Path) -> str:
    """A whitespace-free model name: the folder of ``model.obj`` (ShapeNet), else the file stem."""
    stem = path.parent.name if path.stem == "model" and path.parent.name else path.stem
    return _SAFE_NAME.sub("_", stem).strip("_") or "model"


def import_mesh(
    path: str | os.PathLike,
    *,
    class_id: int,
    source: str | MeshSource = "y-up-m",
    unit_m: float | None = None,
    name: str | None = None,
) -> ShapeInstance:
    """One mesh file as a ``ShapeInstance`` of ``class_id`` in the NOCS frame.

    Args:
        path: an OBJ, PLY, GLB/glTF, STL or OFF file.
        class_id: NOCS class id (0: a distractor).
        source: a ``MESH_SOURCES`` name or a ``MeshSource`` (the axis remap and unit).
        unit_m: metres per file unit, overriding the source's (e.g. 0.001 for millimetres).
        name: the model name (default: from the file, see ``_model_name``).

    Raises:
        DataError: the file is not a usable mesh; ValueError: an unknown class or source.
    """
    path = Path(path)
    if not 0 <= int(class_id) < len(CLASS_NAMES):
        raise ValueError(f"unknown class id {class_id}")
    if isinstance(source, str):
        if source not in MESH_SOURCES:
            raise ValueError(f"unknown mesh source {source!r} (choose from {', '.join(MESH_SOURCES)})")
        source = MESH_SOURCES[source]
    vertices, faces = load_mesh_file(path)
    axes = np.asarray(source.axes, dtype=np.float64)
    vertices = vertices @ axes.T
    if np.linalg.det(axes) < 0:
        faces = faces[:, ::-1]  # a mirror turns the faces inside out
    unit = unit_m if unit_m is not None else source.unit_m
    if unit is not None:
        vertices = vertices * float(unit)
    name = name or _model_name(path)
    instance_id = zlib.crc32(f"{class_id}/{name}".encode()) % 100_000
    faces = np.ascontiguousarray(faces)
    part = Part(vertices, faces, mug_handle_parts(vertices, faces) if class_id == MUG else np.full(len(faces), "body", dtype=object))
    shape = canonicalise([part], class_id=int(class_id), instance_id=instance_id, name=name, split=split_of(instance_id))
    if unit is None:  # no metric size in the file: a plausible one for the category, fixed per model
        rng = np.random.default_rng([SHAPE_STREAM, int(class_id), instance_id, 1])
        shape = replace(shape, scale_m=float(rng.uniform(*DIAGONAL_RANGES_M[int(class_id)])))
    return shape


def _class_from_folder_name(name: str) -> int | None:
    lowered = name.lower()
    return CLASS_IDS[lowered] if lowered in CLASS_IDS and lowered != "bg" else None


@dataclass(frozen=True)
class MeshEntry:
    """A mesh file and how to import it (see ``import_mesh``)."""

    path: str
    class_id: int
    source: str | MeshSource
    unit_m: float | None = None


def find_meshes(
    folder: str | os.PathLike,
    *,
    class_id: int | None = None,
    source: str | MeshSource | None = None,
    unit_m: float | None = None,
) -> list[MeshEntry]:
    """The mesh files under ``folder`` with their class and source, in path order.

    The class and source of a file come from the public layouts when it is in one:
    ``.../<synset>/<model_id>/model.obj`` (ShapeNet synsets of the six classes; ``shapenet``
    source) and ``.../real_<split>/<name>.obj`` (class from the name's prefix; ``real``
    source). Other files take ``class_id`` or, without it, the class named by their folder
    (``mug/``, ``bottle/``...), with ``source`` (default ``y-up-m``).

    Raises:
        DataError: the folder is missing or unreadable, holds no meshes, or a file's class
            cannot be told.
    """
    root = Path(folder)
    if not root.is_dir():
        raise DataError(root, "mesh folder not found" if not root.exists() else "is not a folder")
    try:
        files = sorted(p for p in root.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    except OSError as exc:
        raise DataError(root, f"cannot read folder ({exc.strerror or exc})") from None
    if not files:
        raise DataError(root, f"no meshes found (looked for {', '.join(MESH_SUFFIXES)})")
    entries = []
    for path in files:
        synset = path.parent.parent.name if path.stem == "model" else ""
        real = _REAL_NAME.match(path.stem) if path.parent.name.startswith("real_") else None
        if synset in SHAPENET_SYNSETS:
            entries.append(MeshEntry(str(path), SHAPENET_SYNSETS[synset], source or "shapenet", unit_m))
        elif real:
            entries.append(MeshEntry(str(path), CLASS_IDS[real.group(1).lower()], source or "real", unit_m))
        else:
            cls = class_id if class_id is not None else _class_from_folder_name(path.parent.name)
            if cls is None:
                raise DataError(path, "cannot tell the class: put it in a folder named after its class "
                                f"({', '.join(CLASS_NAMES[1:])}) or pass the class")
            entries.append(MeshEntry(str(path), int(cls), source or "y-up-m", unit_m))
    return entries


@lru_cache(maxsize=1400)
def load_entry(entry: MeshEntry) -> ShapeInstance:
    """The ``ShapeInstance`` of a ``MeshEntry`` (cached; treat it as read-only)."""
    return import_mesh(entry.path, class_id=entry.class_id, source=entry.source, unit_m=entry.unit_m)


def import_mesh_folder(
    folder: str | os.PathLike,
    *,
    class_id: int | None = None,
    source: str | MeshSource | None = None,
    unit_m: float | None = None,
) -> list[ShapeInstance]:
    """Every mesh under ``folder`` (``find_meshes``) as ``ShapeInstance``s, in path order.

    Raises:
        DataError: as ``find_meshes``, or a file is not a usable mesh (nothing is written either way).
    """
    return [load_entry(e) for e in find_meshes(folder, class_id=class_id, source=source, unit_m=unit_m)]


@dataclass(frozen=True)
class MeshLibrary:
    """The meshes of a folder by class, for drawing frame contents from (``FrameRecipe.meshes``).

    Attributes:
        root: the folder.
        entries: its meshes (``find_meshes``).
    """

    root: str
    entries: tuple[MeshEntry, ...]

    def of_class(self, class_id: int) -> tuple[MeshEntry, ...]:
        """The meshes of ``class_id`` (empty when the folder has none: procedural shapes then)."""
        return tuple(e for e in self.entries if e.class_id == int(class_id))

    def digest(self) -> str:
        """A fingerprint of the folder's meshes (names, classes and sizes) for a dataset's settings."""
        import hashlib

        h = hashlib.sha256()
        for e in self.entries:
            h.update(f"{os.path.relpath(e.path, self.root)}|{e.class_id}|{Path(e.path).stat().st_size}\n".encode())
        return h.hexdigest()[:16]


@lru_cache(maxsize=4)
def open_mesh_library(folder: str, *, validate: bool = False) -> MeshLibrary:
    """The ``MeshLibrary`` of ``folder``; ``validate`` loads every mesh now, so a bad file stops a run early.

    Raises:
        DataError: as ``find_meshes`` and (with ``validate``) ``import_mesh``.
    """
    library = MeshLibrary(str(folder), tuple(find_meshes(folder)))
    if validate:
        for entry in library.entries:
            size = load_entry(entry).scale_m
            if not PLAUSIBLE_DIAGONAL_M[0] <= size <= PLAUSIBLE_DIAGONAL_M[1]:
                raise DataError(entry.path, f"is {size:.3g} m across (bounding-box diagonal): not a tabletop object "
                                "in metres; convert the file or import it with unit_m")
    return library
