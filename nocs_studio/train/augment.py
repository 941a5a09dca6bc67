"""The paper's training augmentation: colour gamma and gain, and a small in-plane rotation.

The rotation moves image, instance masks, NOCS map and depth together: colour is interpolated
bilinearly, everything that is a label (instance ids, NOCS coordinates, depth) with the nearest
neighbour, so that no NOCS value or depth is ever a blend of two objects or of object and
background. Pixels rotated in from outside the image are black, unlabelled and without depth.
"""

from __future__ import annotations

import cv2
import numpy as np


def adjust_colour(rgb: np.ndarray, gamma: float, gain: float) -> np.ndarray:
    """``gain * (rgb / 255) ** gamma`` back to uint8 (the paper's gamma and gain augmentation)."""
    scaled = gain * np.power(rgb.astype(np.float32) / 255.0, gamma)
    return np.clip(np.rint(scaled * 255.0), 0, 255).astype(np.uint8)


def rotate_sample(
    rgb: np.ndarray,
    masks: np.ndarray,
    nocs: np.ndarray | None,
    depth_m: np.ndarray | None,
    angle_deg: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Rotate image, (G, H, W) bool masks, (H, W, 3) NOCS map and depth by ``angle_deg`` about the centre.

    Positive angles turn the image counter-clockwise (OpenCV's convention).
    """
    h, w = rgb.shape[:2]
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), float(angle_deg), 1.0)

    def warp(array: np.ndarray, interpolation: int) -> np.ndarray:
        return cv2.warpAffine(array, matrix, (w, h), flags=interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    labels = np.zeros((h, w), np.uint16)
    for k, mask in enumerate(masks):
        labels[mask] = k + 1
    labels = warp(labels, cv2.INTER_NEAREST)
    rotated_masks = labels[None] == np.arange(1, len(masks) + 1, dtype=np.uint16)[:, None, None]
    rotated_nocs = warp(np.ascontiguousarray(nocs, dtype=np.float32), cv2.INTER_NEAREST) if nocs is not None else None
    rotated_depth = warp(np.ascontiguousarray(depth_m, dtype=np.float32), cv2.INTER_NEAREST) if depth_m is not None else None
    return warp(rgb, cv2.INTER_LINEAR), rotated_masks, rotated_nocs, rotated_depth


def augment_sample(
    rgb: np.ndarray,
    masks: np.ndarray,
    nocs: np.ndarray | None,
    depth_m: np.ndarray | None,
    rng: np.random.Generator,
    *,
    gamma_range: tuple[float, float] = (0.8, 1.0),
    gain_range: tuple[float, float] = (0.8, 1.0),
    rotation_deg: float = 5.0,
):
    """Random gamma and gain (uniform in their ranges) and rotation (uniform in +-``rotation_deg``)."""
    gamma = rng.uniform(*gamma_range)
    gain = rng.uniform(*gain_range)
    angle = rng.uniform(-rotation_deg, rotation_deg) if rotation_deg > 0 else 0.0
    rgb = adjust_colour(rgb, gamma, gain)
    if angle != 0.0:
        rgb, masks, nocs, depth_m = rotate_sample(rgb, masks, nocs, depth_m, angle)
    return rgb, masks, nocs, depth_m
