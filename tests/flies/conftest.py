from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    # The world's tensors are small; intra-op threads only add hand-off cost, and on a busy
    # 2-core machine they slow these tests several-fold. Restored for other test folders.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
