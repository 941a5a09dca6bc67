"""NOCS Studio: category-level 6D object pose and size estimation (NOCS), made usable.

Heavy dependencies (torch, open3d, viser) are imported only by the modules that need them, so
importing this package and running ``nocs-studio --help`` stays fast.
"""

from __future__ import annotations

__version__ = "0.1.0"
