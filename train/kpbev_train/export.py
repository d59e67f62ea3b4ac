"""Model files (docs/model-format.md): a safetensors file whose `__metadata__` holds
`kpbev.format_version` = "1" and `kpbev.config` (the config JSON); BatchNorm unfolded (the core
folds it). Reads files of `kpbev model new` and writes the same format (F32 or F16)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import torch

from .config import FORMAT_VERSION, Config, tensor_specs
from .model import KpbevNet

DTYPES = {"F32": np.float32, "F16": np.float16}


def read_safetensors(data: bytes) -> tuple[dict, dict]:
    """`(tensors name -> float32 array, metadata)` of a safetensors file."""
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n].decode("utf-8"))
    base = 8 + n
    meta = header.pop("__metadata__", {}) or {}
    out = {}
    for name, t in header.items():
        dt = DTYPES.get(t["dtype"])
        if dt is None:
            raise ValueError(f"{name}: unsupported dtype {t['dtype']}")
        b, e = t["data_offsets"]
        arr = np.frombuffer(data[base + b:base + e], dtype=np.dtype(dt).newbyteorder("<"))
        out[name] = arr.reshape(t["shape"]).astype(np.float32)
    return out, meta


def write_safetensors(tensors: list, metadata: dict, dtype: str = "F32") -> bytes:
    """`tensors`: `[(name, array)]` in file order; every tensor stored as `dtype`."""
    header = {"__metadata__": metadata}
    chunks, off = [], 0
    for name, arr in tensors:
        a = np.ascontiguousarray(np.asarray(arr, dtype=np.float32).astype(np.dtype(DTYPES[dtype]).newbyteorder("<")))
        raw = a.tobytes()
        header[name] = {"dtype": dtype, "shape": list(a.shape), "data_offsets": [off, off + len(raw)]}
        chunks.append(raw)
        off += len(raw)
    h = json.dumps(header, separators=(",", ":")).encode("utf-8")
    h += b" " * ((-len(h)) % 8)
    return struct.pack("<Q", len(h)) + h + b"".join(chunks)


def state_tensors(net: KpbevNet) -> list:
    """The model's tensors in the core's order, as float32 arrays."""
    sd = net.state_dict()
    out = []
    for name, shape in tensor_specs(net.cfg):
        if name not in sd:
            raise KeyError(f"model has no tensor {name}")
        t = sd[name].detach().cpu().to(torch.float32).numpy()
        if tuple(t.shape) != tuple(shape):
            raise ValueError(f"{name}: shape {t.shape}, the format says {shape}")
        out.append((name, t))
    return out


def model_bytes(net: KpbevNet, dtype: str = "F32") -> bytes:
    meta = {"kpbev.format_version": str(FORMAT_VERSION), "kpbev.config": net.cfg.to_json()}
    return write_safetensors(state_tensors(net), meta, dtype)


def export(net: KpbevNet, path: str | Path, dtype: str = "F32") -> None:
    Path(path).write_bytes(model_bytes(net, dtype))


def load_bytes(data: bytes) -> KpbevNet:
    tensors, meta = read_safetensors(data)
    if meta.get("kpbev.format_version") != str(FORMAT_VERSION):
        raise ValueError(f"unsupported kpbev.format_version {meta.get('kpbev.format_version')!r}")
    cfg = Config.from_json(meta["kpbev.config"])
    net = KpbevNet(cfg)
    specs = dict(tensor_specs(cfg))
    extra = set(tensors) - set(specs)
    missing = set(specs) - set(tensors)
    if extra or missing:
        raise ValueError(f"tensors: missing {sorted(missing)[:3]}, unexpected {sorted(extra)[:3]}")
    sd = net.state_dict()
    for name, arr in tensors.items():
        if tuple(arr.shape) != tuple(specs[name]):
            raise ValueError(f"{name}: shape {arr.shape}, want {specs[name]}")
        sd[name] = torch.from_numpy(arr.copy())
    net.load_state_dict(sd)
    net.eval()
    return net


def load(path: str | Path) -> KpbevNet:
    return load_bytes(Path(path).read_bytes())


def from_checkpoint(path: str | Path) -> KpbevNet:
    """The network of a training checkpoint (`train.py`'s `checkpoint.pt`)."""
    ck = torch.load(path, map_location="cpu", weights_only=False)
    net = KpbevNet(Config.from_json(ck["config"]))
    net.load_state_dict(ck["model"])
    return net.eval()


def main(argv=None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="export a training checkpoint as a model file")
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--dtype", default="F32", choices=["F32", "F16"])
    a = ap.parse_args(argv)
    export(from_checkpoint(a.checkpoint), a.out, a.dtype)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
