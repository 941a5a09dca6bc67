"""One synthetic training frame: pick instances, place them in a background, render, add sensor noise."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..categories import MUG, OBJECT_CLASS_IDS
from .background import Background
from .materials import sample_material
from .placement import SupportPlane, floating_poses, place_on_plane
from .render import Rendering, SceneObject, render
from .sensor_noise import SensorGeometry, combine_chances, noisy_color, noisy_depth, sample_sensor
from .shapes import ShapeInstance, make_shape, nth_instance_id
from .shapes.importer import load_entry, open_mesh_library


@dataclass(frozen=True)
class FrameRecipe:
    """How frames are made (everything that changes the files, apart from the seed).

    Attributes:
        context: True: objects rest on the detected support plane; False: the paper's
            non-context baseline (random poses, pasted over the background).
        objects: (min, max) objects of the six categories per frame.
        distractors: (min, max) distractors per frame (clutter of class 0 that trains the
            background class: boards, screens, boxes, tools, toys, arms; ``shapes.distractors``).
        min_total: fewest objects (categories and distractors) a frame may have.
        pool_sizes: instances per class to draw from, per split (CAMERA has ~180 train models
            per category); small enough that a worker's shape cache holds them all, and larger
            than ``objects[1] + distractors[1]`` (models are distinct within a frame).
        supersample: rays per pixel side for the colour.
        folders_per_room: consecutive frame folders (10 frames each) that share one procedural
            room and camera view, with new objects in every frame: a room costs more to
            render than a frame (every pixel is textured and shadowed), and CAMERA, too,
            composes many frames on each of its real backgrounds.
        sensor_noise: add depth and camera noise to the colour and composed depth.
        meshes: a folder of mesh files (``shapes.importer.find_meshes``): the classes found
            there are drawn from its meshes (all of them, whatever the split), the others stay
            procedural.
        backgrounds: a folder of real RGB-D frames (``real_backgrounds``) to use instead of
            procedural rooms.
    """

    context: bool = True
    objects: tuple[int, int] = (3, 6)
    distractors: tuple[int, int] = (2, 4)
    min_total: int = 5
    pool_sizes: dict[str, int] = field(default_factory=lambda: {"train": 150, "val": 25, "test": 25})
    supersample: int = 1
    folders_per_room: int = 5
    sensor_noise: bool = True
    meshes: str | None = None
    backgrounds: str | None = None


@dataclass(frozen=True)
class SyntheticFrame:
    """A composed frame and its exact labels.

    Attributes:
        rgb: (H, W, 3) uint8 colour (with camera noise when the recipe asks for it).
        depth_m: (H, W) float32 composed depth: background and objects (with sensor noise).
        object_depth_m: (H, W) float32 clean depth of the objects only (CAMERA's ``_depth.png``).
        rendering: the clean rendering (labels: ids, NOCS, normals, handle pixels).
        objects: the visible objects, in instance id order.
        handle_visible: per object, whether a mug's handle shows (True for other classes).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    object_depth_m: np.ndarray
    rendering: Rendering
    objects: tuple[SceneObject, ...]
    handle_visible: tuple[bool, ...]


def draw_shapes(split: str, rng: np.random.Generator, recipe: FrameRecipe) -> list[ShapeInstance]:
    """Random instances of ``split`` for one frame: categories first, then distractors."""
    pool = recipe.pool_sizes[split]
    count = int(rng.integers(recipe.objects[0], recipe.objects[1] + 1))
    distractors = int(rng.integers(recipe.distractors[0], recipe.distractors[1] + 1))
    distractors = max(distractors, recipe.min_total - count)
    classes = [int(c) for c in rng.choice(OBJECT_CLASS_IDS, size=count)] + [0] * distractors
    library = open_mesh_library(recipe.meshes) if recipe.meshes else None
    imported = {c: library.of_class(c) for c in set(classes)} if library else {}
    chosen: list[tuple[int, int]] = []
    for c in classes:  # distinct models: a frame never shows the same model twice
        size = len(imported[c]) if imported.get(c) else pool
        n = int(rng.integers(size))
        while (c, n) in chosen and sum(k == c for k, _ in chosen) < size:  # a tiny pool may run out
            n = int(rng.integers(size))
        chosen.append((c, n))
    return [load_entry(imported[c][n]) if imported.get(c) else make_shape(c, nth_instance_id(split, n)) for c, n in chosen]


def sensor_depth(rendering: Rendering, background: Background, rng: np.random.Generator, *, sensor: SensorGeometry | None = None) -> np.ndarray:
    """The composed depth as a depth sensor would measure it (``sensor_noise``): noise, edge
    dropout, holes on dark, glossy and transparent surfaces, and the occlusion band that the
    sensor's second view leaves beside foreground edges.

    A real background's depth has its own noise and holes already: there only the objects get
    noise, and the background loses just the bands that the inserted objects newly cast on it.
    ``sensor``: the sensor's geometry; None draws one from ``rng``.
    """
    fx = background.intrinsics.fx
    sensor = sample_sensor(rng) if sensor is None else sensor
    shadow = sensor.shadow(rendering.depth_m, fx)
    if background.measured:
        shadow &= ~sensor.shadow(background.depth_m, fx)
    holes = combine_chances(rendering.depth_dropout, rendering.surface_holes)
    depth = noisy_depth(rendering.depth_m, rng, holes=holes, shadow=shadow)
    if background.measured:
        depth = np.where(rendering.instance_ids > 0, depth, np.where(shadow, np.float32(0.0), rendering.depth_m))
    return depth


def compose_frame(
    background: Background,
    support: SupportPlane | None,
    split: str,
    rng: np.random.Generator,
    *,
    recipe: FrameRecipe = FrameRecipe(),
    attempts: int = 6,
) -> SyntheticFrame | None:
    """Place random instances in ``background``, render and label them.

    Args:
        background: the RGB-D background.
        support: its support plane (``detect_support_plane``); needed when ``recipe.context``.
        split: which instances to draw (``train``, ``val``, ``test``).
        rng: the frame's random stream (the frame is a pure function of it and the inputs).
        recipe: how to make the frame.
        attempts: new draws of instances when fewer than ``recipe.min_total`` fit or show.

    Returns:
        The frame, or None when no draw put ``recipe.min_total`` visible objects in view.
    """
    intrinsics = background.intrinsics
    for _ in range(attempts):
        shapes = draw_shapes(split, rng, recipe)
        shapes.sort(key=lambda s: -s.scale_m)  # the big ones first, while there is room
        if recipe.context:
            if support is None:
                return None
            poses = place_on_plane(shapes, support, intrinsics, rng)
        else:
            poses = floating_poses(shapes, intrinsics, rng)
        placed = [(s, p) for s, p in zip(shapes, poses) if p is not None]
        if len(placed) < recipe.min_total:
            continue
        objects = [SceneObject(s, p, sample_material(s, rng), i + 1) for i, (s, p) in enumerate(placed)]
        rendering = render(objects, intrinsics, background=background, supersample=recipe.supersample, depth_test=recipe.context)
        visible = [o for o in objects if rendering.pixel_counts[o.instance_id] > 0]
        if len(visible) < recipe.min_total:
            continue
        # hidden objects (behind real clutter) stay in the scene, but the labels list only what shows
        handles = tuple(o.shape.class_id != MUG or rendering.handle_visible(o.instance_id) for o in visible)
        if recipe.sensor_noise:
            rgb = noisy_color(rendering.rgb, rng)
            depth = sensor_depth(rendering, background, rng)
        else:
            rgb, depth = rendering.rgb, rendering.depth_m
        return SyntheticFrame(rgb, depth, rendering.object_depth_m, rendering, tuple(visible), handles)
    return None
