"""Shared fixtures: tiny datasets made once per test session with the project's CAMERA engine."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def tiny_camera_dataset(tmp_path_factory):
    """A 4-frame CAMERA-layout dataset (val split, 160x120) with gts/ and obj_models/; treat as read-only."""
    from nocs_studio.synth.generate import generate_dataset

    root = tmp_path_factory.mktemp("tiny_camera")
    generate_dataset(root, split="val", count=4, seed=0, scale=0.25, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_sequence(tmp_path_factory):
    """An 8-frame generated sequence (test split, 160x120, 5 objects, sensor noise) in the REAL275
    layout, with scans under obj_models/real_test/; returns the dataset root. Treat as read-only."""
    from nocs_studio.synth.sequence import generate_sequence

    root = tmp_path_factory.mktemp("tiny_sequence")
    generate_sequence(root, frames=8, num_objects=5, scale=0.25, seed=0)
    return root
