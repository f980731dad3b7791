"""afmfit.heap: glibc keeps the memory a batch frees for the next batch instead of unmapping it
and faulting it in again (counted page faults, not time)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from afmfit import heap

GLIBC = sys.platform.startswith("linux") and bool(
    getattr(os, "confstr", lambda _: None)("CS_GNU_LIBC_VERSION"))

# batches as the stacked fits make them: a few arrays of a few hundred kB alive together,
# then freed; the process's minor page faults over 200 such batches
_BATCHES = """
import resource, sys
import numpy as np
from afmfit import heap
set_ = heap.keep_freed_memory() if sys.argv[1] == "on" else False
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for k in range(200):
    arrays = [np.ones(40_000 + 1000 * (k % 7)) for _ in range(12)]  # 12 x ~0.3 MB
    del arrays
print(set_, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str, env=None) -> tuple[bool, int]:
    env = {**{k: v for k, v in os.environ.items() if k not in heap._USER_SETTINGS},
           **(env or {})}
    out = subprocess.run([sys.executable, "-c", _BATCHES, mode], capture_output=True,
                         text=True, check=True, env=env).stdout.split()
    return out[0] == "True", int(out[1])


@pytest.mark.skipif(not GLIBC, reason="glibc's malloc only")
def test_freed_batches_are_reused_without_page_faults():
    """With the thresholds set, 200 batches of 12 arrays of ~0.3 MB fault their memory in once
    (~1 000 faults); with glibc's defaults each batch's arrays are fresh mappings that fault
    in again (tens of thousands)."""
    set_on, on = _faults("on")
    set_off, off = _faults("off")
    assert set_on and not set_off
    assert on * 10 < off, (on, off)
    # what 12 such arrays need once, with room for the interpreter's own pages
    assert on < 3 * 12 * 47_000 * 8 / 4096 + 500, on


@pytest.mark.skipif(not GLIBC, reason="glibc's malloc only")
def test_a_users_own_malloc_settings_are_left_alone():
    env = {"MALLOC_MMAP_THRESHOLD_": "131072"}
    set_on, _ = _faults("on", env)
    assert not set_on


def test_off_glibc_nothing_is_set(monkeypatch):
    monkeypatch.setattr(sys, "platform", "darwin")
    assert heap.keep_freed_memory() is False
