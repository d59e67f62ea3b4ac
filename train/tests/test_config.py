"""The config and tensor list agree with the core's (`kpbev model new` / `kpbev model info`)."""

import subprocess

import pytest

from kpbev_train import export
from kpbev_train.config import PRESETS, Config, preset, tensor_specs


@pytest.mark.parametrize("name", PRESETS)
def test_presets_match_the_core(kpbev_bin, tmp_path, name):
    f = tmp_path / "m.safetensors"
    subprocess.run([str(kpbev_bin), "model", "new", "--preset", name, "--grid", "astyx", "--compact", "--out", str(f)],
                   check=True, capture_output=True)
    tensors, meta = export.read_safetensors(f.read_bytes())
    core = Config.from_json(meta["kpbev.config"])
    mine = preset(name, "astyx", compact=True)
    for field in ("scales", "renderer", "kpbev", "preprocess", "block", "blocks", "widths", "stem_convs",
                  "stem_channels", "fpn_channels", "head_stride", "head_channels", "head_convs", "classes",
                  "kernel_points", "max_neighbors", "bn_eps", "grid"):
        assert getattr(core, field) == getattr(mine, field), field
    assert sorted((n, tuple(s)) for n, s in tensor_specs(mine)) == sorted((n, tuple(t.shape)) for n, t in tensors.items())


def test_json_round_trip():
    cfg = preset("kppillarsbev-ms", "nuscenes", compact=False)
    back = Config.from_json(cfg.to_json())
    assert back == cfg
    assert len(back.groups) == 4 and back.num_classes == 10


def test_kernel_tables_are_the_reference_file(repo):
    """SPEC 3: the unit kernel dispositions are those of shared/reference/kernel-points-2d.json
    itself (K = 7, 15, 19, 1e-6), and a model's kernel points are the table scaled by rho and
    rotated (same radii point by point)."""
    import json
    import os

    import numpy as np
    import pytest

    from kpbev_train.config import reduced, unit_kernel
    from kpbev_train.model import KpbevNet

    path = repo.parent / "shared" / "reference" / "kernel-points-2d.json"
    if not path.exists():
        assert not os.environ.get("CI"), f"{path} is absent"
        pytest.skip(f"{path} is absent")
    ref = json.loads(path.read_text())["dispositions"]
    for k in (7, 15, 19):
        np.testing.assert_allclose(unit_kernel(k), np.array(ref[str(k)]), rtol=0, atol=1e-6)
    with pytest.raises(ValueError):
        unit_kernel(9)
    cfg = reduced("kpbev-ss")
    net = KpbevNet(cfg, seed=5)
    (_, m), = net.kpconv_layers()
    pts = m.kernel_points.detach().numpy().astype(np.float64)
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), m.rho * np.hypot(*unit_kernel(15).T), atol=1e-5)
