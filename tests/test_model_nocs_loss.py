"""NOCS bins, decoding and the NOCS loss (bins and soft-L1), with the symmetry loss."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from nocs_studio.categories import BOTTLE, CAMERA, CAN, MUG, SYMMETRIC_CLASS_IDS
from nocs_studio.geometry import rotation_about_y
from nocs_studio.model.nocs_coding import bin_centres, decode_nocs, nocs_to_bins
from nocs_studio.model.nocs_loss import nocs_loss, rotate_nocs_about_y, soft_l1, symmetry_rotations

SYMMETRIC = tuple(sorted(SYMMETRIC_CLASS_IDS))
M = 8
BINS = 32


def _cylinder_nocs(num: int, generator: torch.Generator) -> torch.Tensor:
    """(num, 3, M, M) float64 NOCS values inside the cylinder about y (stay in [0, 1] when rotated)."""
    radius = 0.5 * torch.rand((num, 1, M, M), generator=generator, dtype=torch.float64).sqrt()
    angle = 2 * math.pi * torch.rand((num, 1, M, M), generator=generator, dtype=torch.float64)
    y = torch.rand((num, 1, M, M), generator=generator, dtype=torch.float64)
    return torch.cat([0.5 + radius * torch.cos(angle), y, 0.5 + radius * torch.sin(angle)], dim=1)


def _perfect_logits(nocs: torch.Tensor) -> torch.Tensor:
    """(N, 3, B, M, M) logits putting all mass (exp(-1e4) elsewhere) on each value's bin."""
    one_hot = torch.nn.functional.one_hot(nocs_to_bins(nocs, BINS), BINS)  # (N, 3, M, M, B)
    return 1e4 * one_hot.permute(0, 1, 4, 2, 3).to(nocs.dtype)


def _valid(num: int, generator: torch.Generator) -> torch.Tensor:
    valid = torch.rand((num, M, M), generator=generator) > 0.3
    valid[:, 0, 0] = True
    return valid


def test_bin_centres_round_trip_within_half_a_bin():
    values = torch.linspace(0, 1, 10001, dtype=torch.float64)
    bins = nocs_to_bins(values, BINS)
    assert bins.min() == 0 and bins.max() == BINS - 1
    decoded = bin_centres(BINS, dtype=torch.float64)[bins]
    assert float((decoded - values).abs().max()) <= 1 / 64 + 1e-12
    # bin k holds [k/32, (k+1)/32): spot checks by hand
    assert nocs_to_bins(torch.tensor([0.0, 1 / 32 - 1e-6, 1 / 32, 0.5, 1.0]), BINS).tolist() == [0, 0, 1, 16, 31]


def test_decode_bin_centre_and_expectation_of_perfect_logits():
    generator = torch.Generator().manual_seed(0)
    nocs = torch.rand((2, 3, M, M), generator=generator, dtype=torch.float64)
    logits = _perfect_logits(nocs)
    for decoding in ("bin_centre", "expectation"):
        decoded = decode_nocs(logits, mode="bins", decoding=decoding)
        assert decoded.shape == (2, 3, M, M)
        assert float((decoded - nocs).abs().max()) <= 1 / 64 + 1e-9
    # expectation of two equal neighbouring bins is their common edge
    two = torch.full((1, 3, BINS, 1, 1), -1e4, dtype=torch.float64)
    two[:, :, 10], two[:, :, 11] = 0.0, 0.0
    assert torch.allclose(decode_nocs(two, decoding="expectation"), torch.full((1, 3, 1, 1), 11 / 32, dtype=torch.float64))
    # regression output is clamped to the NOCS cube
    raw = torch.tensor([-0.2, 0.3, 1.4]).view(1, 3, 1, 1, 1)
    assert decode_nocs(raw, mode="regression").flatten().tolist() == pytest.approx([0.0, 0.3, 1.0])


def test_soft_l1_values_by_hand():
    d = torch.tensor([0.0, 0.05, -0.1, 0.3, -1.0])
    # 5 d^2 inside |d| <= 0.1, |d| - 0.05 outside (continuous at the knee: 0.05)
    assert soft_l1(d).tolist() == pytest.approx([0.0, 0.0125, 0.05, 0.25, 0.95])


@pytest.mark.parametrize("mode", ["bins", "regression"])
def test_loss_is_zero_for_perfect_outputs_and_positive_otherwise(mode):
    generator = torch.Generator().manual_seed(1)
    nocs = _cylinder_nocs(4, generator)
    valid = _valid(4, generator)
    labels = torch.tensor([BOTTLE, CAMERA, CAN, MUG])
    perfect = _perfect_logits(nocs) if mode == "bins" else nocs[:, :, None]
    loss = nocs_loss(perfect, nocs, valid, labels, mode=mode, symmetric_class_ids=SYMMETRIC)
    assert float(loss) == pytest.approx(0.0, abs=1e-12)
    wrong = perfect.roll(1, dims=-1)  # each pixel gets its neighbour's prediction
    assert float(nocs_loss(wrong, nocs, valid, labels, mode=mode, symmetric_class_ids=SYMMETRIC)) > 0.01


@pytest.mark.parametrize("mode", ["bins", "regression"])
def test_symmetry_loss_invariant_to_rotation_about_y_for_symmetric_classes_only(mode):
    generator = torch.Generator().manual_seed(2)
    nocs = _cylinder_nocs(1, generator)
    valid = _valid(1, generator)
    rotated_gt = rotate_nocs_about_y(nocs, torch.as_tensor(rotation_about_y(math.radians(60)))[None])[:, 0]
    random_output = torch.randn((1, 3, BINS if mode == "bins" else 1, M, M), generator=generator, dtype=torch.float64)
    perfect = _perfect_logits(nocs) if mode == "bins" else nocs[:, :, None]

    def loss(output, gt, class_id):
        return float(nocs_loss(output, gt, valid, torch.tensor([class_id]), mode=mode, symmetric_class_ids=SYMMETRIC))

    for class_id in (BOTTLE, CAN):
        assert loss(random_output, rotated_gt, class_id) == pytest.approx(loss(random_output, nocs, class_id), rel=1e-9)
        assert loss(perfect, rotated_gt, class_id) == pytest.approx(0.0, abs=1e-12)
    for class_id in (CAMERA, MUG):  # a mug is not symmetric for the loss
        assert loss(perfect, nocs, class_id) == pytest.approx(0.0, abs=1e-12)
        assert loss(perfect, rotated_gt, class_id) > 0.05
        assert loss(random_output, rotated_gt, class_id) != pytest.approx(loss(random_output, nocs, class_id), rel=1e-3)


def test_symmetry_rotations_are_the_six_yaws():
    rotations = symmetry_rotations(6, dtype=torch.float64)
    assert rotations.shape == (6, 3, 3)
    assert torch.allclose(rotations[0], torch.eye(3, dtype=torch.float64))
    assert torch.allclose(rotations[1], torch.as_tensor(rotation_about_y(math.pi / 3)))
    # rotation of NOCS - 0.5: the cylinder axis (x = z = 0.5) stays put, y is untouched
    axis = torch.tensor([0.5, 0.2, 0.5], dtype=torch.float64).view(1, 3, 1, 1)
    assert torch.allclose(rotate_nocs_about_y(axis, rotations), axis[:, None].expand(1, 6, 3, 1, 1))


def test_loss_ignores_pixels_outside_the_mask_and_rois_without_labels():
    generator = torch.Generator().manual_seed(3)
    nocs = torch.rand((2, 3, M, M), generator=generator, dtype=torch.float64)
    valid = _valid(2, generator)
    labels = torch.tensor([CAMERA, CAMERA])
    perfect = _perfect_logits(nocs)
    garbage_outside = torch.where(valid[:, None, None], perfect, torch.randn_like(perfect))
    assert float(nocs_loss(garbage_outside, nocs, valid, labels)) == pytest.approx(0.0, abs=1e-12)
    # the second RoI has no valid pixel: it neither counts nor divides the mean
    no_labels = valid.clone()
    no_labels[1] = False
    wrong = torch.randn_like(perfect)
    only_first = nocs_loss(wrong, nocs, no_labels, labels)
    assert float(only_first) == pytest.approx(float(nocs_loss(wrong[:1], nocs[:1], valid[:1], labels[:1])), rel=1e-12)
    # nothing valid: zero, still differentiable
    output = torch.randn_like(perfect, requires_grad=True)
    empty = nocs_loss(output, nocs, torch.zeros_like(valid), labels)
    empty.backward()
    assert float(empty.detach()) == 0.0 and output.grad is not None and float(output.grad.abs().max()) == 0.0


def test_loss_value_by_hand_for_uniform_logits():
    # uniform logits: cross-entropy = log(B) at every pixel, whatever the target
    nocs = torch.rand((3, 3, M, M), dtype=torch.float64)
    uniform = torch.zeros((3, 3, BINS, M, M), dtype=torch.float64)
    valid = torch.ones((3, M, M), dtype=torch.bool)
    loss = nocs_loss(uniform, nocs, valid, torch.tensor([BOTTLE, CAMERA, MUG]), symmetric_class_ids=SYMMETRIC)
    assert float(loss) == pytest.approx(np.log(BINS), rel=1e-12)
