"""Test-session setup shared by the tests and the doctests."""

import os

import torch

if "PYTEST_XDIST_WORKER" in os.environ:
    # one torch thread per test worker: workers sharing the cores with several threads
    # each oversubscribe the CPU and run many times slower
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)
