"""Baselines the NOCS method is compared with (the paper's ICP baseline)."""

from __future__ import annotations

from .icp import IcpBaseline, icp_pose

__all__ = ["IcpBaseline", "icp_pose"]
