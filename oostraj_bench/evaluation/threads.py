"""Torch's intra-op thread count, pinned for a fit or a prediction and restored after: CPU
reductions split over threads can round differently, so a fit is reproducible only at a pinned count."""

from __future__ import annotations

import contextlib
import sys




@contextlib.contextmanager
def torch_threads(n: int, import_torch: bool = True):
    """Within: torch's intra-op thread count is ``n``, restored afterwards. CPU reductions split
    over threads can round differently, so a fit is reproducible only at a pinned count. With
    ``import_torch = False`` nothing happens where no model has imported torch."""
    torch = sys.modules.get("torch")
    if torch is None and import_torch:
        import torch
    if torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def one_torch_thread():
    """While the check predicts windows one at a time: torch (where the model imported it) on one
    intra-op thread, restored afterwards. A batch of one gains nothing from more, and on a busy
    machine the idle threads' waiting made each single prediction of the default OOSTraj 25
    times slower (0.2 s instead of 8 ms on 2 cores under load)."""
    return torch_threads(1, import_torch=False)
