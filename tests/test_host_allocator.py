"""glibc's raised mmap threshold: large freed blocks are reused, not faulted in again."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from acstate_wrapper.host_allocator import KEPT_BLOCK_BYTES, keep_large_blocks, runs_on_glibc

GLIBC = runs_on_glibc()
PAGES = (64 << 20) // os.sysconf("SC_PAGE_SIZE")
"""Pages of the 64 MiB block each touch writes."""

# Touches a 64 MiB block (above glibc's adaptive limit of 32 MiB) twice, freeing it between,
# and prints the page faults of each touch and what keep_large_blocks returned.
# (glibc's malloc itself: numpy asks the kernel for huge pages, which hides the faults).
TOUCH_TWICE = """
import ctypes, json, resource, sys
from acstate_wrapper.host_allocator import keep_large_blocks
kept = keep_large_blocks() if sys.argv[1] == "keep" else None
libc = ctypes.CDLL(None)
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = (ctypes.c_void_p,)
def faults_of_a_touch():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = libc.malloc(64 << 20)
    ctypes.memset(block, 1, 64 << 20)
    libc.free(block)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
print(json.dumps({"kept": kept, "faults": [faults_of_a_touch(), faults_of_a_touch()]}))
"""


def touch_twice(mode: str, **environment: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_"))}
    result = subprocess.run(
        [sys.executable, "-c", TOUCH_TWICE, mode],
        env={**clean, **environment},
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(result.stdout)


@pytest.mark.skipif(not GLIBC, reason="the setting is glibc's; other allocators are left alone")
def test_a_raised_threshold_reuses_a_freed_large_block_without_faulting_it_in_again():
    default = touch_twice("default")
    kept = touch_twice("keep")
    # glibc's default maps the block afresh for each touch: every page faults both times.
    assert default["faults"][1] > PAGES // 2
    assert kept["kept"] == KEPT_BLOCK_BYTES
    assert kept["faults"][0] > PAGES // 2
    assert kept["faults"][1] < PAGES // 10


@pytest.mark.skipif(not GLIBC, reason="the setting is glibc's; other allocators are left alone")
@pytest.mark.parametrize(
    "environment",
    [
        {"MALLOC_MMAP_THRESHOLD_": "131072"},
        {"MALLOC_TRIM_THRESHOLD_": "131072"},
        {"GLIBC_TUNABLES": "glibc.malloc.mmap_threshold=131072"},
    ],
)
def test_a_threshold_the_environment_sets_is_left_as_it_is(environment):
    run = touch_twice("keep", **environment)
    assert run["kept"] is None
    assert run["faults"][1] > PAGES // 2


@pytest.mark.parametrize("bad", [0, -1, 2**31, 1.5])
def test_a_threshold_glibc_cannot_take_is_refused_with_the_range(bad):
    with pytest.raises((ValueError, TypeError), match="block_bytes"):
        keep_large_blocks(bad)


def test_the_acstate_command_keeps_large_blocks(monkeypatch, capsys):
    import acstate_wrapper.cli as cli

    calls = []
    monkeypatch.setattr(cli, "keep_large_blocks", lambda: calls.append("kept"))
    cli.main(["discover", "--print-config"])
    assert calls == ["kept"]
    assert '"seed"' in capsys.readouterr().out
