"""GT NOCS targets cropped to RoIs, and predictions pasted back into the image."""

from __future__ import annotations

import math

import numpy as np
import torch
from torchvision.models.detection.roi_heads import project_masks_on_boxes
from torchvision.ops import roi_align

from nocs_studio.model.nocs_paste import box_regions, paste_crops, paste_in_image, paste_nocs_crops, paste_nocs_in_image
from nocs_studio.model.nocs_targets import crop_nocs_targets
from nocs_studio.model.transform import NocsTransform

H, W = 40, 50
ROWS, COLS = (10, 29), (12, 37)  # the object's pixels, inclusive


def _affine_nocs(u, v):
    """A NOCS map linear in the pixel coordinates (values 0.55..0.95: any bled-in 0 would show)."""
    u, v = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
    return np.stack([0.6 + 0.01 * (u - 12), 0.7 + 0.005 * (v - 10), 0.9 - 0.004 * (u - 12) - 0.003 * (v - 10)], axis=-1)


def _scene():
    """Object 0 (affine NOCS) with object 1 (NOCS 0.1) touching its right side; background 0."""
    v, u = np.mgrid[0:H, 0:W]
    masks = np.zeros((2, H, W), np.uint8)
    masks[0, ROWS[0]:ROWS[1] + 1, COLS[0]:COLS[1] + 1] = 1
    masks[1, ROWS[0]:ROWS[1] + 1, COLS[1] + 1:COLS[1] + 9] = 1
    nocs = np.where(masks[0, ..., None] > 0, _affine_nocs(u, v), 0.0)
    nocs = np.where(masks[1, ..., None] > 0, 0.1, nocs)
    return torch.as_tensor(nocs.transpose(2, 0, 1)), torch.as_tensor(masks)


def _roi_align_sample_coords(start: float, length: float, size: int) -> np.ndarray:
    """(size, S) pixel coordinates where roi_align(aligned=False, sampling_ratio=-1) samples a RoI side."""
    length = max(length, 1.0)
    samples = math.ceil(length / size)
    cell = length / size
    return start + (np.arange(size)[:, None] + (np.arange(samples)[None] + 0.5) / samples) * cell


def test_crop_gives_the_exact_values_inside_and_no_background_at_the_border():
    nocs, masks = _scene()
    size = 13
    box = torch.tensor([[COLS[0], ROWS[0], COLS[1] + 1, ROWS[1] + 1]], dtype=torch.float64)
    targets, valid = crop_nocs_targets(nocs, masks, box, torch.tensor([0]), size)
    assert targets.shape == (1, 3, size, size) and valid.shape == (1, size, size)

    # validity is exactly torchvision's mask target (> 0.5) for the same RoI
    mask_target = project_masks_on_boxes(masks, box.float(), torch.tensor([0]), size)
    assert torch.equal(valid[0], mask_target[0] > 0.5)
    assert valid.sum() > 0.8 * size * size

    # bins whose samples' bilinear neighbours are all object pixels: the affine map at the bin centre
    xs = _roi_align_sample_coords(COLS[0], COLS[1] + 1 - COLS[0], size)
    ys = _roi_align_sample_coords(ROWS[0], ROWS[1] + 1 - ROWS[0], size)
    inside_x = (np.floor(xs).min(1) >= COLS[0]) & (np.floor(xs).max(1) + 1 <= COLS[1])
    inside_y = (np.floor(ys).min(1) >= ROWS[0]) & (np.floor(ys).max(1) + 1 <= ROWS[1])
    interior = inside_y[:, None] & inside_x[None, :]
    assert interior.sum() >= 60
    expected = _affine_nocs(xs.mean(1)[None, :], ys.mean(1)[:, None])  # (size, size, 3)
    got = targets[0].permute(1, 2, 0).numpy()
    np.testing.assert_allclose(got[interior], expected[interior], atol=1e-6)

    # every valid bin, border included, is a mean of this object's own values: nothing from the
    # zeros below or from the neighbour's 0.1 on the right
    object_values = nocs[:, masks[0] > 0]
    low, high = object_values.min(dim=1).values, object_values.max(dim=1).values
    on_object = targets[0][:, valid[0]]
    assert bool(((on_object >= low[:, None] - 1e-9) & (on_object <= high[:, None] + 1e-9)).all())
    assert bool((targets[0][:, ~valid[0]] == 0).all())

    # the naive crop (RoIAlign of the NOCS map alone) does bleed there: the data exercises the border
    rois = torch.cat([torch.zeros(1, 1, dtype=torch.float64), box], dim=1)
    naive = roi_align(nocs[None], rois, (size, size), 1.0)[0]
    assert float((low[:, None] - naive[:, valid[0]]).max()) > 0.05


def test_crop_keeps_instances_apart_and_handles_no_rois():
    nocs, masks = _scene()
    box = torch.tensor([[COLS[1] - 3.0, ROWS[0], COLS[1] + 9.0, ROWS[1] + 1.0]], dtype=torch.float64)
    targets, valid = crop_nocs_targets(nocs, masks, box, torch.tensor([1]), 7)
    assert valid.any()
    assert torch.allclose(targets[0][:, valid[0]], torch.tensor(0.1, dtype=torch.float64))
    empty_targets, empty_valid = crop_nocs_targets(nocs, masks, box[:0], torch.tensor([], dtype=torch.int64), 7)
    assert empty_targets.shape == (0, 3, 7, 7) and empty_valid.shape == (0, 7, 7)


def _crop_and_paste(nocs, masks, box, size, image_shape, scale_xy=(1.0, 1.0)):
    targets, _ = crop_nocs_targets(nocs, masks, box, torch.tensor([0]), size)
    mask_grid = project_masks_on_boxes(masks, box.float(), torch.tensor([0]), size)[:, None].to(targets.dtype)
    pasted_mask = paste_in_image(mask_grid, box, image_shape, scale_xy=scale_xy)[0, 0]
    pasted = paste_nocs_in_image(targets, mask_grid, box, image_shape, scale_xy=scale_xy)[0]
    return pasted_mask.numpy(), pasted.permute(1, 2, 0).numpy()


def test_crop_then_paste_round_trips_mask_and_nocs():
    nocs, masks = _scene()
    box = torch.tensor([[COLS[0] - 2.0, ROWS[0] - 1.5, COLS[1] + 2.5, ROWS[1] + 2.0]], dtype=torch.float64)
    pasted_mask, pasted = _crop_and_paste(nocs, masks, box, 28, (H, W))
    truth = masks[0].numpy() > 0
    mine = pasted_mask > 0.5
    assert (mine & truth).sum() / (mine | truth).sum() >= 0.97
    v, u = np.mgrid[0:H, 0:W]
    # bilinear resampling of a linear map is exact away from the border
    core = np.zeros_like(truth)
    core[ROWS[0] + 2:ROWS[1] - 1, COLS[0] + 2:COLS[1] - 1] = True
    np.testing.assert_allclose(pasted[core], _affine_nocs(u, v)[core], atol=1e-6)
    # and at the border no zero bleeds in: every mask pixel lies in the object's value range
    values = _affine_nocs(u, v)[truth]
    on = pasted[mine & truth]
    assert (on >= values.min(0) - 1e-9).all() and (on <= values.max(0) + 1e-9).all()
    far = np.ones_like(truth)
    far[ROWS[0] - 4:ROWS[1] + 5, COLS[0] - 4:COLS[1] + 5] = False
    assert (pasted[far] == 0).all() and (pasted_mask[far] == 0).all()
    assert np.abs(on - _affine_nocs(u, v)[mine & truth]).mean() < 0.004


def test_paste_maps_a_half_resolution_network_image_back_exactly():
    # The network saw the image at half size; the NOCS map there is the full-size map sampled at
    # the small image's pixel centres (continuous coordinates scale exactly with the resize).
    scale = 0.5
    big_h, big_w = 2 * H, 2 * W

    def nocs_at_big(u_big, v_big):  # affine in the big image's pixel coordinates
        return _affine_nocs(12 + (np.asarray(u_big) - 24) / 2.0, 10 + (np.asarray(v_big) - 20) / 2.0)

    v, u = np.mgrid[0:H, 0:W]
    small_nocs = nocs_at_big((u + 0.5) / scale - 0.5, (v + 0.5) / scale - 0.5)
    masks = np.zeros((1, H, W), np.uint8)
    masks[0, ROWS[0]:ROWS[1] + 1, COLS[0]:COLS[1] + 1] = 1
    nocs = torch.as_tensor(np.where(masks[0, ..., None] > 0, small_nocs, 0.0).transpose(2, 0, 1))
    box = torch.tensor([[COLS[0] - 1.0, ROWS[0] - 1.0, COLS[1] + 2.0, ROWS[1] + 2.0]], dtype=torch.float64)
    pasted_mask, pasted = _crop_and_paste(nocs, torch.as_tensor(masks), box, 28, (big_h, big_w), (scale, scale))
    big_v, big_u = np.mgrid[0:big_h, 0:big_w]
    # the object's pixels in the big image: continuous extent scaled by 2
    truth = ((big_u + 0.5) >= 2 * COLS[0]) & ((big_u + 0.5) <= 2 * (COLS[1] + 1)) \
        & ((big_v + 0.5) >= 2 * ROWS[0]) & ((big_v + 0.5) <= 2 * (ROWS[1] + 1))
    mine = pasted_mask > 0.5
    assert (mine & truth).sum() / (mine | truth).sum() >= 0.97
    core = np.zeros_like(truth)
    core[2 * ROWS[0] + 4:2 * ROWS[1] - 2, 2 * COLS[0] + 4:2 * COLS[1] - 2] = True
    np.testing.assert_allclose(pasted[core], nocs_at_big(big_u, big_v)[core], atol=1e-6)


def test_transform_resizes_the_nocs_target_with_the_masks():
    transform = NocsTransform(48, 64, [0.5, 0.5, 0.5], [0.25, 0.25, 0.25])
    transform.train()
    image = torch.rand(3, 96, 128)
    masks = torch.zeros((1, 96, 128), dtype=torch.uint8)
    masks[0, 30:61, 41:90] = 1
    nocs = torch.rand(3, 96, 128) * 0.8 + 0.1
    nocs = nocs * masks[0]
    target = {"boxes": torch.tensor([[41.0, 30.0, 90.0, 61.0]]), "labels": torch.tensor([3]), "masks": masks,
              "nocs": nocs}
    images, targets = transform([image], [target])
    resized = targets[0]
    assert images.image_sizes[0] == (48, 64)
    assert resized["nocs"].shape == (3, 48, 64) and resized["masks"].shape == (1, 48, 64)
    # nearest neighbour, like the masks: nonzero exactly on the resized mask, and only original values
    assert torch.equal(resized["nocs"].amax(0) > 0, resized["masks"][0] > 0)
    assert torch.isin(resized["nocs"][0][resized["masks"][0] > 0], nocs[0]).all()


def test_crops_are_the_full_paste_on_windows_outside_which_it_is_zero():
    nocs, masks = _scene()
    boxes = torch.tensor([[COLS[0] - 2.0, ROWS[0] - 1.5, COLS[1] + 2.5, ROWS[1] + 2.0],
                          [COLS[1] - 3.0, ROWS[0], COLS[1] + 9.0, ROWS[1] + 1.0],
                          [80.0, 70.0, 90.0, 75.0]], dtype=torch.float64)  # the last lies off the image
    for scale_xy, shape in (((1.0, 1.0), (H, W)), ((0.5, 0.5), (2 * H, 2 * W))):
        targets, _ = crop_nocs_targets(nocs, masks, boxes, torch.tensor([0, 1, 0]), 28)
        mask_grid = project_masks_on_boxes(masks, boxes.float(), torch.tensor([0, 1, 0]), 28)[:, None].to(targets.dtype)
        full_masks = paste_in_image(mask_grid, boxes, shape, scale_xy=scale_xy)
        full_nocs = paste_nocs_in_image(targets, mask_grid, boxes, shape, scale_xy=scale_xy, pasted_masks=full_masks)
        regions = box_regions(boxes, 28, shape, scale_xy=scale_xy)
        assert regions[2] is None and regions[0] is not None and regions[1] is not None
        mask_crops = paste_crops(mask_grid, boxes, regions, scale_xy=scale_xy)
        nocs_crops = paste_nocs_crops(targets, mask_grid, boxes, regions, scale_xy=scale_xy, pasted_masks=mask_crops)
        assert mask_crops[2].shape == (1, 0, 0) and nocs_crops[2].shape == (3, 0, 0)
        assert not full_masks[2].any() and not full_nocs[2].any()
        for n in range(2):
            row0, row1, col0, col1 = regions[n]
            # the window is box-sized (the box plus half a grid cell each side, in output pixels)
            x1, y1, x2, y2 = (boxes[n] / scale_xy[0]).tolist()
            assert x1 - 2 <= col0 and col1 <= x2 + 3 and y1 - 2 <= row0 and row1 <= y2 + 3
            assert torch.equal(mask_crops[n], full_masks[n, :, row0:row1, col0:col1])
            assert torch.equal(nocs_crops[n], full_nocs[n, :, row0:row1, col0:col1])
            assert mask_crops[n].max() > 0.9 and nocs_crops[n].max() >= 0.1 - 1e-9  # object 1 is all 0.1
            for pasted in (full_masks[n], full_nocs[n]):
                outside = pasted.clone()
                outside[:, row0:row1, col0:col1] = 0
                assert not outside.any()
