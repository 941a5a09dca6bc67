"""The CAMERA engine: context-aware mixed-reality training data, offline, on the CPU.

Pipeline, one module per step:

- ``shapes``: procedural, seeded models of the six categories and distractors, canonicalised
  to NOCS (``make_shape``), with disjoint train/val/test instance ids;
- ``scenes``: procedural tabletop rooms rendered to an RGB-D ``background.Background``;
- ``placement``: support-plane detection in the background's depth and resting placements
  (``floating_poses`` for the non-context baseline);
- ``render``: open3d raycasting of depth, ids, exact NOCS, shading and shadows, composited over
  the background (``materials``, ``textures``, ``shading``), ``sensor_noise`` for realism;
- ``compose``: one labelled frame; ``writer``: the public CAMERA layout; ``generate``: the
  deterministic, sharded, resumable dataset driver behind ``nocs-studio generate``;
  ``preview``: contact sheets; ``consistency``: re-fitted poses against the stored GT;
- ``sequence``: static tabletop scenes filmed along a hand-held ``trajectory``, in the REAL275
  layout with per-frame camera poses (``generate --sequence``, ``generate_sequence``);
- ``shapes.importer``: mesh files (OBJ/PLY/GLB, the public ``obj_models``) canonicalised to NOCS
  (``generate --meshes``); ``real_backgrounds``: real RGB-D frames as backgrounds
  (``generate --backgrounds``).

Heavy libraries (open3d, opencv) are imported inside the functions that need them.
"""

from __future__ import annotations
