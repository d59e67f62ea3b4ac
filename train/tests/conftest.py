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
def kpbev_release() -> Path:
    """The release CLI as built (never built here): skipped when absent."""
    b = REPO / "target" / "release" / "kpbev"
    if not b.exists():
        pytest.skip(f"{b} is absent (cargo build --release --bin kpbev)")
    return b


@pytest.fixture(scope="session")
def sim_root(kpbev_release, tmp_path_factory) -> Path:
    """A simulated dataset in the nuScenes v1.0-mini layout (`kpbev sim`, 2 scenes = the
    devkit's mini_train scene-0061 and mini_val scene-0103, 40 samples each)."""
    pytest.importorskip("nuscenes", reason="nuscenes-devkit is absent (scripts/devkit-venv.sh)")
    root = tmp_path_factory.mktemp("nuscenes-sim")
    subprocess.run([str(kpbev_release), "sim", "--out", str(root), "--scenes", "2", "--seed", "11"],
                   check=True, capture_output=True)
    return root


@pytest.fixture(scope="session")
def sim_nusc(sim_root):
    from kpbev_train.data import nuscenes

    return nuscenes.open_dataset(sim_root, "v1.0-mini")


@pytest.fixture(scope="session")
def kpbev_bin() -> Path:
    """The release CLI (scripts/test builds it before pytest runs; built here when missing)."""
    b = REPO / "target" / "release" / "kpbev"
    if not b.exists():
        subprocess.run(["cargo", "build", "--release", "--bin", "kpbev"], cwd=REPO, check=True)
    return b
