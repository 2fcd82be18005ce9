import os

import pytest
import torch

from visrep import registry

os.environ.setdefault("MUJOCO_GL", "egl")
torch.set_num_threads(2)


@pytest.fixture(autouse=True)
def _seed_and_threads():
    torch.manual_seed(0)
    yield
    torch.set_num_threads(2)  # a run with torch_threads=N changes the process-wide setting


@pytest.fixture
def one_thread():
    """Small-network tests run on one torch thread (no sync overhead, no oversubscription)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def registry_rows():
    """Registry tables restored after the test, whatever it registered."""
    saved = [(t, dict(t)) for t in (registry.PARADIGMS, registry.SECTIONS, *registry.TABLES.values())]
    yield
    for table, rows_before in saved:
        table.clear()
        table.update(rows_before)
