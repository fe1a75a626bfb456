"""Test-session setup shared by the tests and the doctests."""

import os
import tempfile
from collections.abc import Iterator

import pytest
import torch

if "PYTEST_XDIST_WORKER" in os.environ:
    # one torch thread per test worker: workers sharing the cores with several threads
    # each oversubscribe the CPU and run many times slower
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)


@pytest.fixture(autouse=True, scope="session")
def _temporary_files_under_pytest(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Route ``tempfile``'s folders (a wrapper's pretrained encoder, SB3's default log
    folder, doctests' ``mkdtemp``), in this process and in the subprocesses tests start,
    under pytest's own temporary root, which pytest prunes: a test session leaves nothing
    in the system's temporary folder."""
    folder = str(tmp_path_factory.mktemp("tempfile"))
    previous, previous_env = tempfile.tempdir, os.environ.get("TMPDIR")
    tempfile.tempdir, os.environ["TMPDIR"] = folder, folder
    yield
    tempfile.tempdir = previous
    if previous_env is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = previous_env
