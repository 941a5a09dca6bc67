"""The allocator tuning: applied once per process on glibc, off with NOCS_STUDIO_KEEP_FREED_MEMORY=0."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

CODE = "from nocs_studio.runtime import keep_freed_memory as k; print(k(), k())"


def _run(**env) -> str:
    done = subprocess.run([sys.executable, "-c", CODE], env={**os.environ, **env}, capture_output=True,
                          text=True, check=True)
    return done.stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc",
                    reason="mallopt is glibc's")
def test_thresholds_set_once_on_glibc():
    assert _run(NOCS_STUDIO_KEEP_FREED_MEMORY="1") == "True True"


def test_environment_turns_it_off():
    assert _run(NOCS_STUDIO_KEEP_FREED_MEMORY="0") == "False False"
