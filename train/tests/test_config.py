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
