"""Distractors (class 0): everyday clutter that is not one of the six categories.

Besides generic clutter (boxes, books, balls), the kinds include what a model trained without
them mistook for the categories on real frames: flat boards printed with dot grids, fiducial
markers or checkerboards and boxes covered with them ("camera"), monitors on their stands
("camera", "laptop"), printed cereal and cardboard boxes, drills, toys (a plastic carrot),
wipes canisters and marker pens ("bottle", "mug", "bowl"), and robot arms ("laptop"). They
train the background class: their pixels are labelled, but never as a category.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from .parts import Part, box, cylinder_between, cylinder_x, cylinder_y, lathe, oriented_box

GENERIC_KINDS = ("box", "book", "phone", "sphere", "torus", "blob")
"""Everyday clutter (the first kinds: an id draws the same one of them as before the others existed)."""

DISTRACTOR_KINDS = GENERIC_KINDS + ("board", "monitor", "printed_box", "drill", "toy", "canister", "marker", "arm")


def _box(rng: np.random.Generator) -> list[Part]:
    size = np.sort(rng.uniform(0.04, 0.22, size=3))
    size = rng.permutation(size) if rng.random() < 0.5 else size[[1, 0, 2]]  # mostly lying flat
    return [box(-size / 2 + [0, size[1] / 2, 0], size / 2 + [0, size[1] / 2, 0], "box")]


def _book(rng: np.random.Generator) -> list[Part]:
    width, length = rng.uniform(0.12, 0.22), rng.uniform(0.17, 0.30)
    thickness = rng.uniform(0.01, 0.05)
    board = rng.uniform(0.0015, 0.003)
    inset = rng.uniform(0.002, 0.004)
    hw, hl = width / 2, length / 2
    return [
        box([-hw, 0.0, -hl], [hw, board, hl], "cover"),
        box([-hw, thickness - board, -hl], [hw, thickness, hl], "cover"),
        box([-hw, 0.0, -hl], [-hw + board, thickness, hl], "cover"),  # the spine
        box([-hw + board * 0.5, board * 0.5, -hl + inset], [hw - inset, thickness - board * 0.5, hl - inset], "pages"),
    ]


def _phone(rng: np.random.Generator) -> list[Part]:
    width, length = rng.uniform(0.062, 0.08), rng.uniform(0.13, 0.165)
    thickness = rng.uniform(0.007, 0.011)
    bezel = rng.uniform(0.002, 0.006)
    hw, hl = width / 2, length / 2
    return [
        box([-hw, 0.0, -hl], [hw, thickness, hl], "case"),
        box([-hw + bezel, thickness - 0.0005, -hl + bezel * 1.5], [hw - bezel, thickness + 0.0003, hl - bezel * 1.5], "screen"),
    ]


def _sphere(rng: np.random.Generator) -> list[Part]:
    radius = rng.uniform(0.025, 0.08)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    mesh.apply_translation([0.0, radius, 0.0])
    return [Part.from_trimesh(mesh, "ball")]


def _torus(rng: np.random.Generator) -> list[Part]:
    major = rng.uniform(0.03, 0.08)
    minor = major * rng.uniform(0.2, 0.45)
    mesh = trimesh.creation.torus(major, minor, major_sections=40, minor_sections=16)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # ring axis z -> y: lies flat
    mesh.apply_translation([0.0, minor, 0.0])
    return [Part.from_trimesh(mesh, "ring")]


def _blob(rng: np.random.Generator) -> list[Part]:
    """A smooth lumpy stone: an icosphere displaced along its radius by a few random waves."""
    radius = rng.uniform(0.03, 0.08)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    directions = np.asarray(mesh.vertices)
    waves = rng.normal(size=(5, 3)) * rng.uniform(1.0, 3.0, size=(5, 1))
    phases = rng.uniform(0, 2 * np.pi, size=5)
    amplitude = rng.uniform(0.04, 0.1, size=5)
    bumps = (amplitude * np.cos(directions @ waves.T + phases)).sum(axis=1)
    stretch = rng.uniform(0.7, 1.3, size=3)
    vertices = directions * (1.0 + np.clip(bumps, -0.4, 0.6))[:, None] * stretch * radius
    vertices[:, 1] -= vertices[:, 1].min()
    return [Part(vertices, np.asarray(mesh.faces, dtype=np.int64), np.full(len(mesh.faces), "blob", dtype=object)).outward()]


def _board(rng: np.random.Generator) -> list[Part]:
    """A printed board (dots, markers, checks: ``board`` faces): lying flat, standing on a foot, or a
    box covered with the print (a calibration target, a fiducial box)."""
    style = rng.choice(["flat", "flat", "standing", "cube"])
    if style == "flat":
        width, length = rng.uniform(0.12, 0.4), rng.uniform(0.15, 0.45)
        thickness = rng.uniform(0.003, 0.02)
        return [box([-width / 2, 0.0, -length / 2], [width / 2, thickness, length / 2], "board")]
    if style == "standing":
        width, height = rng.uniform(0.14, 0.36), rng.uniform(0.12, 0.3)
        thickness = rng.uniform(0.005, 0.015)
        foot = rng.uniform(0.05, 0.1)
        lift = rng.uniform(0.008, 0.02)
        return [
            box([-width / 2, lift * 0.5, -thickness / 2], [width / 2, lift * 0.5 + height, thickness / 2], "board"),
            box([-width * 0.35, 0.0, -foot / 2], [width * 0.35, lift, foot / 2], "foot"),
        ]
    size = rng.uniform(0.08, 0.3, size=3)
    return [box([-size[0] / 2, 0.0, -size[2] / 2], [size[0] / 2, size[1], size[2] / 2], "board")]


def _monitor(rng: np.random.Generator) -> list[Part]:
    """A flat screen on a stand: a thin dark housing, the screen on its front (+z), a neck and a foot."""
    width = rng.uniform(0.26, 0.45)
    height = width * rng.uniform(0.56, 0.7)
    thickness = rng.uniform(0.012, 0.035)
    bezel = rng.uniform(0.004, 0.015)
    gap = rng.uniform(0.04, 0.12)  # from the desk to the housing's bottom edge
    foot_w, foot_d = rng.uniform(0.12, 0.24), rng.uniform(0.1, 0.17)
    neck_w = rng.uniform(0.03, 0.07)
    neck_z = -thickness / 2 - rng.uniform(0.0, 0.03)
    foot_t = rng.uniform(0.008, 0.018)
    return [
        box([-width / 2, gap, -thickness / 2], [width / 2, gap + height, thickness / 2], "bezel"),
        box([-width / 2 + bezel, gap + bezel, thickness / 2 - 0.001], [width / 2 - bezel, gap + height - bezel, thickness / 2 + 0.0008], "screen"),
        box([-neck_w / 2, foot_t * 0.5, neck_z - 0.02], [neck_w / 2, gap + height * 0.55, -thickness / 2 + 0.002], "stand"),
        box([-foot_w / 2, 0.0, neck_z - foot_d * 0.6], [foot_w / 2, foot_t, neck_z + foot_d * 0.4], "stand"),
    ]


def _printed_box(rng: np.random.Generator) -> list[Part]:
    """A cereal or tea box printed all over (``printed`` faces), or a brown shipping box with a tape
    strip on its lid; standing or lying."""
    if rng.random() < 0.35:
        size = rng.uniform([0.14, 0.08, 0.12], [0.36, 0.3, 0.3])
        tape = rng.uniform(0.04, 0.06)
        return [
            box([-size[0] / 2, 0.0, -size[2] / 2], [size[0] / 2, size[1], size[2] / 2], "cardboard"),
            box([-size[0] / 2 - 0.0005, size[1] - 0.001, -tape / 2], [size[0] / 2 + 0.0005, size[1] + 0.0008, tape / 2], "tape"),
        ]
    if rng.random() < 0.7:  # a cereal box: tall and thin
        size = np.array([rng.uniform(0.14, 0.26), rng.uniform(0.2, 0.33), rng.uniform(0.05, 0.09)])
    else:  # a tea or cracker box
        size = rng.uniform([0.06, 0.04, 0.05], [0.2, 0.14, 0.12])
    if rng.random() < 0.3:  # lying on its broad side
        size = size[[0, 2, 1]]
    return [box([-size[0] / 2, 0.0, -size[2] / 2], [size[0] / 2, size[1], size[2] / 2], "printed")]


def _drill(rng: np.random.Generator) -> list[Part]:
    """A cordless drill standing on its battery: motor housing along +x, chuck and bit in front, a
    grip down to the battery pack."""
    battery = rng.uniform([0.07, 0.05, 0.06], [0.1, 0.08, 0.085])
    grip_len = rng.uniform(0.08, 0.12)
    grip_w = rng.uniform(0.03, 0.04)
    body_r = rng.uniform(0.026, 0.036)
    body_len = rng.uniform(0.13, 0.2)
    lean = np.radians(rng.uniform(5, 20))
    top = battery[1] + grip_len * np.cos(lean)
    axis_y = top + body_r * 0.6
    back = -battery[0] * 0.45
    grip_axes = np.array([[np.cos(lean), np.sin(lean), 0.0], [-np.sin(lean), np.cos(lean), 0.0], [0.0, 0.0, 1.0]]).T
    grip_centre = np.array([back + grip_w + grip_len * np.sin(lean) * 0.5, battery[1] + grip_len * np.cos(lean) * 0.5, 0.0])
    chuck_len, chuck_r = rng.uniform(0.03, 0.05), body_r * rng.uniform(0.5, 0.7)
    front = back + body_len
    bit_len = rng.uniform(0.02, 0.07)
    return [
        box([-battery[0] / 2, 0.0, -battery[2] / 2], [battery[0] / 2, battery[1], battery[2] / 2], "battery"),
        oriented_box(grip_centre, grip_axes, np.array([grip_w, grip_len + 0.02, grip_w * 0.9]), "grip"),
        cylinder_x([back + body_len / 2, axis_y, 0.0], body_r, body_len, "housing", sections=28),
        cylinder_x([front + chuck_len / 2, axis_y, 0.0], chuck_r, chuck_len, "chuck", sections=20),
        cylinder_x([front + chuck_len + bit_len / 2, axis_y, 0.0], chuck_r * 0.18, bit_len, "chuck", sections=8),
    ]


def _toy(rng: np.random.Generator) -> list[Part]:
    """A plastic toy: a blocky figure, a toy car, or a carrot (an orange cone with green leaves) lying down."""
    style = rng.choice(["figure", "car", "carrot"])
    if style == "figure":
        s = rng.uniform(0.6, 1.4)
        leg, body, head = 0.05 * s, 0.06 * s, 0.025 * s
        width = 0.05 * s
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=head)
        sphere.apply_translation([0.0, leg + body + head * 0.9, 0.0])
        return [
            box([-width / 2, 0.0, -0.012 * s], [-0.004 * s, leg, 0.012 * s], "toy"),
            box([0.004 * s, 0.0, -0.012 * s], [width / 2, leg, 0.012 * s], "toy"),
            box([-width / 2, leg, -0.015 * s], [width / 2, leg + body, 0.015 * s], "toy_body"),
            cylinder_y([-width / 2 - 0.008 * s, leg + body * 0.55, 0.0], 0.008 * s, body * 0.9, "toy", sections=12),
            cylinder_y([width / 2 + 0.008 * s, leg + body * 0.55, 0.0], 0.008 * s, body * 0.9, "toy", sections=12),
            Part.from_trimesh(sphere, "toy"),
        ]
    if style == "car":
        length, width = rng.uniform(0.08, 0.2), rng.uniform(0.04, 0.09)
        wheel = rng.uniform(0.12, 0.2) * length
        body_h = rng.uniform(0.25, 0.4) * length
        parts = [
            box([-length / 2, wheel * 0.6, -width / 2], [length / 2, wheel * 0.6 + body_h, width / 2], "toy_body"),
            box([-length * 0.25, wheel * 0.6 + body_h, -width * 0.42], [length * 0.2, wheel * 0.6 + body_h * 1.8, width * 0.42], "toy"),
        ]
        for x in (-length * 0.32, length * 0.32):
            for z in (-width / 2, width / 2):
                matrix = np.eye(4)
                matrix[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # the wheel's axis along z
                parts.append(cylinder_y([0.0, 0.0, 0.0], wheel, width * 0.18, "tyre", sections=16).transformed(matrix)
                             .transformed(np.array([[1, 0, 0, x], [0, 1, 0, wheel], [0, 0, 1, z], [0, 0, 0, 1.0]])))
        return parts
    length = rng.uniform(0.1, 0.2)
    radius = length * rng.uniform(0.12, 0.2)
    profile = [[0.0, 0.0], [radius * 0.15, length * 0.02], [radius * 0.55, length * 0.35], [radius * 0.9, length * 0.8],
               [radius, length * 0.95], [radius * 0.6, length], [0.0, length]]
    root = lathe(np.array(profile), "toy", sections=20)
    leaves = lathe(np.array([[0.0, length * 0.98], [radius * 0.5, length * 1.0], [radius * 0.25, length * 1.25], [0.0, length * 1.35]]), "leaves", sections=10)
    lie = np.array([[0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, radius], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])  # +y to +x, resting on y = 0
    lie[0, 3] = -length * 0.6
    return [root.transformed(lie), leaves.transformed(lie)]


def _canister(rng: np.random.Generator) -> list[Part]:
    """A wipes or snack canister: taller and wider than a can, a plastic wall (``canister``) and a
    lid of another colour, no neck."""
    radius = rng.uniform(0.04, 0.07)
    height = rng.uniform(0.15, 0.27)
    lid = rng.uniform(0.015, 0.035)
    over = rng.uniform(0.0, 0.004)
    dome = rng.uniform(0.0, 0.012)
    round_ = rng.uniform(0.002, 0.008)
    profile = [[0.0, 0.0], [radius - round_, 0.0], [radius, round_], [radius, height - lid],
               [radius + over, height - lid], [radius + over, height], [radius * 0.6, height + dome * 0.8], [0.0, height + dome]]
    return [lathe(np.array(profile), ["canister", "canister", "canister", "lid", "lid", "lid", "lid"], sections=40)]


def _marker(rng: np.random.Generator) -> list[Part]:
    """A marker pen lying on the table: a barrel and a cap of the ink's colour (along x)."""
    radius = rng.uniform(0.006, 0.011)
    length = rng.uniform(0.11, 0.15)
    cap = length * rng.uniform(0.3, 0.4)
    cap_r = radius * rng.uniform(1.05, 1.2)
    profile = [[0.0, 0.0], [radius * 0.5, 0.0], [radius, radius * 0.8], [radius, length - cap], [cap_r, length - cap],
               [cap_r, length - radius * 0.5], [cap_r * 0.7, length], [0.0, length]]
    pen = lathe(np.array(profile), ["barrel", "barrel", "barrel", "cap", "cap", "cap", "cap"], sections=16)
    lie = np.array([[0.0, 1.0, 0.0, -length / 2], [-1.0, 0.0, 0.0, cap_r], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return [pen.transformed(lie)]


def _arm(rng: np.random.Generator) -> list[Part]:
    """A small robot arm on the table: a round base, two links with joint drums and a two-finger gripper."""
    base_r, base_h = rng.uniform(0.05, 0.085), rng.uniform(0.04, 0.09)
    link_r = rng.uniform(0.022, 0.04)
    upper, fore = rng.uniform(0.16, 0.28), rng.uniform(0.14, 0.24)
    shoulder = np.array([0.0, base_h + link_r, 0.0])
    a = np.radians(rng.uniform(-10, 45))  # upper link from the vertical, leaning to +x
    elbow = shoulder + upper * np.array([np.sin(a), np.cos(a), 0.0])
    b = np.radians(rng.uniform(-70, 10))  # forearm from the horizontal
    finger = rng.uniform(0.03, 0.06)
    b = max(b, float(np.arcsin(np.clip((2.0 * link_r - elbow[1]) / (fore + finger), -1.0, 1.0))))  # the fingers stay above the table
    direction = np.array([np.cos(b), np.sin(b), 0.0])
    wrist = elbow + fore * direction
    tip = wrist + direction * finger
    side = np.array([0.0, 0.0, 1.0])
    joint = link_r * rng.uniform(1.15, 1.4)
    drum = link_r * rng.uniform(2.2, 2.8)
    parts = [
        cylinder_y([0.0, base_h / 2, 0.0], base_r, base_h, "joint", sections=32),
        cylinder_between(shoulder - side * drum / 2, shoulder + side * drum / 2, joint, "joint"),
        cylinder_between(elbow - side * drum / 2, elbow + side * drum / 2, joint, "joint"),
        cylinder_between(shoulder, elbow, link_r, "link"),
        cylinder_between(elbow, wrist, link_r * 0.85, "link"),
        cylinder_y(shoulder - [0.0, link_r * 0.5 + base_h * 0.25, 0.0], link_r * 1.1, link_r + base_h * 0.5, "link", sections=24),
    ]
    axes = np.stack([direction, np.cross(side, direction), side], axis=1)
    for offset in (-1.0, 1.0):
        centre = (wrist + tip) / 2 + side * offset * link_r * 0.55
        parts.append(oriented_box(centre, axes, np.array([finger, link_r * 0.5, link_r * 0.3]), "gripper"))
    return parts


DISTRACTOR_BUILDERS: dict[str, Callable[[np.random.Generator], list[Part]]] = {
    "box": _box,
    "book": _book,
    "phone": _phone,
    "sphere": _sphere,
    "torus": _torus,
    "blob": _blob,
    "board": _board,
    "monitor": _monitor,
    "printed_box": _printed_box,
    "drill": _drill,
    "toy": _toy,
    "canister": _canister,
    "marker": _marker,
    "arm": _arm,
}
