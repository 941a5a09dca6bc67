"""2D overlays: boxes land on the pixels the camera model gives, maps encode what they show."""

from __future__ import annotations

import numpy as np

from nocs_studio.geometry import Intrinsics, make_transform, rotation_about_y
from nocs_studio.overlays import (
    AXIS_COLORS,
    depth_to_rgb,
    draw_mask_outlines,
    draw_posed_box,
    nocs_error,
    nocs_error_to_rgb,
    nocs_to_rgb,
)

K = Intrinsics(100.0, 100.0, 49.5, 39.5, 100, 80)


def test_box_corners_are_drawn_at_their_projection():
    image = np.zeros((80, 100, 3), dtype=np.uint8)
    rt = make_transform(np.eye(3), [0.0, 0.0, 1.0])
    draw_posed_box(image, rt, np.array([0.2, 0.2, 0.2]), K, color=(10, 200, 30), thickness=1, axes=False,
                   antialias=False)
    # Near face (z = 0.9) corners: u = 49.5 +- 100 * 0.1 / 0.9 = 49.5 +- 11.1 -> 38.4 / 60.6.
    near = image[39, 38:62]
    assert tuple(image[int(round(39.5 - 11.11)), 50]) == (10, 200, 30)  # top edge of the near face
    assert tuple(image[39, int(round(49.5 - 11.11))]) == (10, 200, 30)  # left edge
    assert tuple(image[39, 49]) == (0, 0, 0)  # the box is hollow: its centre stays black
    # Far face (z = 1.1): 49.5 +- 9.09; its left edge at u = 40.4 is drawn too.
    assert tuple(image[39, 40]) == (10, 200, 30)
    assert near.any()


def test_axes_point_along_the_pose():
    image = np.zeros((80, 100, 3), dtype=np.uint8)
    rt = make_transform(rotation_about_y(np.pi / 2), [0.0, 0.0, 1.0])  # object x -> camera -z
    draw_posed_box(image, rt, np.array([0.4, 0.4, 0.4]), K, color=(255, 255, 255), thickness=1, antialias=False)
    # Object y is camera y (down in the image): the green axis runs from the centre downwards.
    assert tuple(image[int(39.5 + 0.2 / 1.0 * 100) - 3, 50]) == AXIS_COLORS[1]
    # Object z -> camera +x: the blue axis runs to the right of the centre.
    assert tuple(image[40, 49 + 10]) == AXIS_COLORS[2]


def test_box_behind_camera_draws_nothing_and_dashed_leaves_gaps():
    image = np.zeros((80, 100, 3), dtype=np.uint8)
    draw_posed_box(image, make_transform(np.eye(3), [0, 0, -1.0]), np.ones(3) * 0.2, K, color=(255, 0, 0))
    assert not image.any()
    solid = draw_posed_box(np.zeros_like(image), make_transform(np.eye(3), [0, 0, 1.0]), np.ones(3) * 0.5, K,
                           color=(255, 0, 0), thickness=1, axes=False, antialias=False)
    dashed = draw_posed_box(np.zeros_like(image), make_transform(np.eye(3), [0, 0, 1.0]), np.ones(3) * 0.5, K,
                            color=(255, 0, 0), thickness=1, axes=False, dashed=True, antialias=False)
    assert 0 < (dashed[..., 0] > 0).sum() < 0.8 * (solid[..., 0] > 0).sum()


def test_nocs_to_rgb_encodes_xyz_and_masks_background():
    nocs = np.zeros((2, 2, 3), dtype=np.float32)
    nocs[0, 0] = (1.0, 0.5, 0.0)
    nocs[1, 1] = (0.2, 0.2, 0.2)
    mask = np.array([[True, False], [False, False]])
    rgb = nocs_to_rgb(nocs, mask)
    assert tuple(rgb[0, 0]) == (255, 128, 0)
    assert tuple(rgb[1, 1]) == (0, 0, 0)


def test_depth_map_black_where_missing_and_ordered_by_depth():
    depth = np.array([[0.0, 1.0, 2.0, 3.0]], dtype=np.float32)
    rgb = depth_to_rgb(depth)
    assert tuple(rgb[0, 0]) == (0, 0, 0)
    # Turbo runs blue (near) to red (far): the far pixel is redder, the near one bluer.
    assert rgb[0, 3, 0] > rgb[0, 1, 0] and rgb[0, 1, 2] > rgb[0, 3, 2]
    assert not depth_to_rgb(np.zeros((3, 3))).any()


def test_mask_outline_draws_only_the_border():
    image = np.zeros((20, 20, 3), dtype=np.uint8)
    mask = np.zeros((20, 20), dtype=bool)
    mask[5:15, 5:15] = True
    draw_mask_outlines(image, [mask], [(0, 255, 0)], thickness=1)
    assert tuple(image[5, 10]) == (0, 255, 0) and tuple(image[10, 5]) == (0, 255, 0)
    assert tuple(image[10, 10]) == (0, 0, 0)


def test_nocs_error_map_values_and_colours():
    gt = np.full((1, 3, 3), 0.5, dtype=np.float32)
    pred = gt.copy()
    pred[0, 1] += (0.3, 0.4, 0.0)  # error 0.5
    mask = np.array([[True, True, False]])
    error = nocs_error(pred, gt, mask)
    np.testing.assert_allclose(error[0, :2], [0.0, 0.5], atol=1e-6)
    assert np.isnan(error[0, 2])
    rgb = nocs_error_to_rgb(error, max_error=0.2)
    assert rgb[0, 1].sum() > 500          # saturated: bright
    assert rgb[0, 0].sum() < 30           # no error: dark
    assert tuple(rgb[0, 2]) == (0, 0, 0)  # outside the mask
