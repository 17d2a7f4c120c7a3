"""Torch's intra-op thread count for the length of a job: a run's training, a matrix's
evaluation, a zoo build or one of its stages set it to the job's ``threads`` and give the caller
back what it had, however the job ends.  Worker processes that set it once for their whole life
(``sweep``'s and the zoo's workers) call ``torch.set_num_threads`` themselves.

    with torch_threads(cfg.threads):
        ...

Torch is imported on entry, so importing this module costs nothing."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)`` and restore the previous count after it."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
