"""concordctl.threads.torch_threads: the job's thread count inside, the caller's back after, also
when the job fails."""

import pytest
import torch

from concordctl.threads import torch_threads


def test_torch_threads_sets_and_restores():
    before = torch.get_num_threads()
    want = 1 if before != 1 else 2
    with torch_threads(want):
        assert torch.get_num_threads() == want
    assert torch.get_num_threads() == before
    with pytest.raises(RuntimeError):
        with torch_threads(want):
            raise RuntimeError("the job failed")
    assert torch.get_num_threads() == before
