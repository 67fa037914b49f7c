"""Shared test set-up: one torch thread (measured 5-10x faster here), headless matplotlib."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass
