"""Shared fixtures of the kpbev package's tests.

Data and binaries the tests need beyond the package itself: the Astyx and nuScenes files in
``../shared/datasets`` (or ``$KPBEV_DATASETS``), the release CLI ``target/release/kpbev``
(or ``$KPBEV_BIN``) and the C API's shared library ``target/release/libkpbev_ffi.so`` (or
``$KPBEV_FFI_LIB``), which ``scripts/test`` builds before it runs these tests. A test that
lacks one of them fails when ``CI`` is set and is skipped, with the reason, otherwise.
"""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def need(what, present):
    """Fails (CI) or skips (elsewhere) the calling test when ``present`` is false."""
    if present:
        return
    msg = f"missing: {what}"
    if os.environ.get("CI"):
        pytest.fail(f"{msg} (CI is set, so this is a failure)")
    pytest.skip(msg)


def datasets():
    d = os.environ.get("KPBEV_DATASETS")
    return Path(d) if d else ROOT.parent / "shared" / "datasets"


@pytest.fixture(scope="session")
def repo_root():
    return ROOT


@pytest.fixture(scope="session")
def astyx_root():
    root = datasets() / "astyx-hires2019"
    need(f"the Astyx dataset ({root})", (root / "radar_6455").is_dir())
    return root


@pytest.fixture(scope="session")
def nuscenes_pcds():
    d = datasets() / "nuscenes-mini-radar-front"
    files = sorted(d.glob("*.pcd")) if d.is_dir() else []
    need(f"the nuScenes radar files ({d})", files)
    return files


@pytest.fixture(scope="session")
def kpbev_bin():
    b = Path(os.environ.get("KPBEV_BIN", ROOT / "target" / "release" / "kpbev"))
    need(f"the release CLI {b} (cargo build --release)", b.is_file())
    return b


@pytest.fixture(scope="session")
def ffi_lib():
    lib = Path(os.environ.get("KPBEV_FFI_LIB", ROOT / "target" / "release" / "libkpbev_ffi.so"))
    need(f"the C API library {lib} (cargo build --release -p kpbev-ffi)", lib.is_file())
    return lib


@pytest.fixture(scope="session")
def shipped_model():
    return (ROOT / "models" / "astyx-kpbev-ms.safetensors").read_bytes()


@pytest.fixture(scope="session")
def small_model():
    """A compact random-weight kpbev-ms model on the Astyx grid."""
    import kpbev

    return kpbev.random_model("kpbev-ms", "astyx", seed=7, compact=True)
