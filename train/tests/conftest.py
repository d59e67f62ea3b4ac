import subprocess
import sys
from pathlib import Path

import pytest
import torch

TRAIN = Path(__file__).resolve().parents[1]
REPO = TRAIN.parent
sys.path.insert(0, str(TRAIN))
torch.set_num_threads(1)

from kpbev_train.data import astyx  # noqa: E402


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def astyx_root():
    root = astyx.default_root()
    if root is None:
        pytest.skip("../shared/datasets/astyx-hires2019 is absent (set KPBEV_DATASETS)")
    return root


@pytest.fixture(scope="session")
def kpbev_bin() -> Path:
    """The release CLI (scripts/test builds it before pytest runs; built here when missing)."""
    b = REPO / "target" / "release" / "kpbev"
    if not b.exists():
        subprocess.run(["cargo", "build", "--release", "--bin", "kpbev"], cwd=REPO, check=True)
    return b
