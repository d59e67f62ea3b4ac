"""The `kpbev.config` JSON of a model file (docs/model-format.md), the presets of SPEC 10, and
the tensor list a config implies (mirrors core/src/model/config.rs, config_json.rs and
weights.rs `for_each_tensor`)."""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

RAW_FEATURES = 5
REG_OUTPUTS = 6
STAGES = 4
FORMAT_VERSION = 1

PRESETS = [
    "pointpillars-ss",
    "pointpillars-ms",
    "kppillars-ss",
    "kppillars-ms",
    "kpbev-ss",
    "kpbev-ms",
    "kppillarsbev-ss",
    "kppillarsbev-ms",
]

NUSCENES_CLASSES = [
    "car", "truck", "bus", "trailer", "construction_vehicle",
    "pedestrian", "bicycle", "motorcycle", "barrier", "traffic_cone",
]


def f32(v: float) -> float:
    """`v` rounded to f32 (as the core reads every JSON number)."""
    return float(np.float32(v))


@dataclass
class Group:
    classes: int
    reg_mean: list = field(default_factory=lambda: [0.0] * REG_OUTPUTS)
    reg_std: list = field(default_factory=lambda: [1.0] * REG_OUTPUTS)
    first_class: int = 0


@dataclass
class Config:
    """Every field of the model-format config, with the core's defaults."""

    grid: dict
    scales: int
    renderer: str
    classes: list
    groups: list
    preset: str = ""
    render_channels: int = 64
    kpbev: dict | None = None
    preprocess: dict | None = None
    kernel_points: int = 15
    max_neighbors: int = 64
    feature_mean: list = field(default_factory=lambda: [0.0] * RAW_FEATURES)
    feature_std: list = field(default_factory=lambda: [1.0] * RAW_FEATURES)
    max_age_us: int = 500000
    max_lead_us: int = 100000
    bn_eps: float = 1e-3
    block: str = "bottleneck"
    stem_convs: int = 2
    stem_channels: int = 32
    blocks: list = field(default_factory=lambda: [3, 6, 6, 3])
    widths: list = field(default_factory=lambda: [24, 48, 64, 96])
    fpn_channels: int = 128
    head_stride: int = 4
    head_channels: int = 96
    head_convs: int = 4
    score_threshold: float = 0.05
    nms_iou: float = 0.1
    pre_nms_top_k: int = 1000

    # ---- derived quantities (config.rs) ----
    @property
    def cell(self) -> float:
        return f32(self.grid["cell"])

    def cell_at(self, scale: int) -> np.float32:
        return np.float32(self.grid["cell"]) * np.float32(1 << scale)

    def width(self, scale: int) -> int:
        return int(round(float(np.float32(self.grid["x_max"]) - np.float32(self.grid["x_min"])) / self.cell)) >> scale

    def height(self, scale: int) -> int:
        return int(round(float(np.float32(self.grid["y_max"]) - np.float32(self.grid["y_min"])) / self.cell)) >> scale

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    @property
    def head_stride_log2(self) -> int:
        return {2: 1, 4: 2, 8: 3, 16: 4}[self.head_stride]

    @property
    def head_stage(self) -> int:
        return max(self.head_stride_log2 - 1, 0)

    def point_channels(self) -> int:
        return RAW_FEATURES + (self.preprocess["channels"] if self.preprocess else 0)

    def stage_out(self, s: int) -> int:
        w = self.widths[s]
        return w if self.block == "basic" else 4 * w

    def stage_in(self, s: int) -> int:
        if s == 0:
            return self.stem_channels
        if s < self.scales:
            return self.stage_out(s - 1) + self.render_channels
        return self.stage_out(s - 1)

    def kpbev_radius(self, scale: int) -> tuple[float, float]:
        f = np.float32(1 << scale)
        return float(np.float32(self.kpbev["rho"]) * f), float(np.float32(self.kpbev["rho_k"]) * f)

    # ---- JSON ----
    def to_json(self) -> str:
        d = {
            "preset": self.preset,
            "grid": {k: float(self.grid[k]) for k in ("x_min", "x_max", "y_min", "y_max", "cell")},
            "scales": self.scales,
            "renderer": self.renderer,
            "render_channels": self.render_channels,
            "kpbev": None if self.kpbev is None else {"rho": float(self.kpbev["rho"]), "rho_k": float(self.kpbev["rho_k"])},
            "preprocess": None if self.preprocess is None else dict(self.preprocess),
            "kernel_points": self.kernel_points,
            "max_neighbors": self.max_neighbors,
            "feature_mean": [float(v) for v in self.feature_mean],
            "feature_std": [float(v) for v in self.feature_std],
            "max_age_us": self.max_age_us,
            "max_lead_us": self.max_lead_us,
            "bn_eps": float(self.bn_eps),
            "backbone": {"block": self.block, "stem_convs": self.stem_convs, "stem_channels": self.stem_channels,
                         "blocks": list(self.blocks), "widths": list(self.widths)},
            "fpn": {"channels": self.fpn_channels, "head_stride": self.head_stride},
            "head": {"channels": self.head_channels, "convs": self.head_convs},
            "classes": list(self.classes),
            "groups": [{"classes": g.classes, "reg_mean": [float(v) for v in g.reg_mean],
                        "reg_std": [float(v) for v in g.reg_std]} for g in self.groups],
            "score_threshold": float(self.score_threshold),
            "nms_iou": float(self.nms_iou),
            "pre_nms_top_k": self.pre_nms_top_k,
        }
        return json.dumps(d)

    @staticmethod
    def from_json(text: str | dict) -> "Config":
        d: dict[str, Any] = json.loads(text) if isinstance(text, str) else text
        for key in ("grid", "scales", "renderer", "classes", "groups"):
            if key not in d:
                raise ValueError(f"config: missing {key}")
        g = d["grid"]
        grid = {k: f32(g[k]) for k in ("x_min", "x_max", "y_min", "y_max", "cell")}
        if d["renderer"] not in ("pointpillars", "kpbev"):
            raise ValueError("config: renderer")
        kp = d.get("kpbev")
        if kp is not None:
            kp = {"rho": f32(kp["rho"]), "rho_k": f32(kp["rho_k"])}
        elif d["renderer"] == "kpbev":
            raise ValueError("config: kpbev")
        pre = d.get("preprocess")
        if pre is not None:
            pre = {"layers": int(pre.get("layers", 3)), "channels": int(pre.get("channels", 64)),
                   "rho": f32(pre.get("rho", 2.5)), "rho_k": f32(pre.get("rho_k", 1.0))}
        b = d.get("backbone") or {}
        fp = d.get("fpn") or {}
        h = d.get("head") or {}
        groups = []
        first = 0
        for gr in d["groups"]:
            grp = Group(int(gr["classes"]), [f32(v) for v in gr.get("reg_mean", [0.0] * 6)],
                        [f32(v) for v in gr.get("reg_std", [1.0] * 6)], first)
            first += grp.classes
            groups.append(grp)
        cfg = Config(
            grid=grid, scales=int(d["scales"]), renderer=d["renderer"], classes=list(d["classes"]), groups=groups,
            preset=d.get("preset", ""), render_channels=int(d.get("render_channels", 64)), kpbev=kp,
            preprocess=pre, kernel_points=int(d.get("kernel_points", 15)),
            max_neighbors=int(d.get("max_neighbors", 64)),
            feature_mean=[f32(v) for v in d.get("feature_mean", [0.0] * 5)],
            feature_std=[f32(v) for v in d.get("feature_std", [1.0] * 5)],
            max_age_us=int(d.get("max_age_us", 500000)), max_lead_us=int(d.get("max_lead_us", 100000)),
            bn_eps=f32(d.get("bn_eps", 1e-3)), block=b.get("block", "bottleneck"),
            stem_convs=int(b.get("stem_convs", 2)), stem_channels=int(b.get("stem_channels", 32)),
            blocks=[int(v) for v in b.get("blocks", [3, 6, 6, 3])],
            widths=[int(v) for v in b.get("widths", [24, 48, 64, 96])],
            fpn_channels=int(fp.get("channels", 128)), head_stride=int(fp.get("head_stride", 4)),
            head_channels=int(h.get("channels", 96)), head_convs=int(h.get("convs", 4)),
            score_threshold=f32(d.get("score_threshold", 0.05)), nms_iou=f32(d.get("nms_iou", 0.1)),
            pre_nms_top_k=int(d.get("pre_nms_top_k", 1000)),
        )
        cfg.validate()
        return cfg

    def validate(self) -> None:
        for extent in (self.grid["x_max"] - self.grid["x_min"], self.grid["y_max"] - self.grid["y_min"]):
            n = extent / (16 * self.grid["cell"])
            if abs(n - round(n)) > 1e-4 or n < 1:
                raise ValueError("config: grid extent not divisible by 16*cell")
        if self.scales not in (1, 4):
            raise ValueError("config: scales")
        if self.block not in ("basic", "bottleneck"):
            raise ValueError("config: backbone.block")
        if sum(g.classes for g in self.groups) != len(self.classes):
            raise ValueError("config: groups do not cover the classes")

    def copy(self) -> "Config":
        return copy.deepcopy(self)


def preset(name: str, grid: str = "astyx", compact: bool = True) -> Config:
    """`Config::preset` (core/src/model/config.rs) with identity statistics."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; one of {', '.join(PRESETS)}")
    ms = name.endswith("-ms")
    pre = name.startswith("kppillars")  # kppillars and kppillarsbev
    kp_renderer = name.startswith("kpbev") or name.startswith("kppillarsbev")
    rho_k = 1.0 if name.startswith("kppillarsbev") else 0.6
    if grid == "astyx":
        g = {"x_min": 0.0, "x_max": 96.0, "y_min": -48.0, "y_max": 48.0, "cell": 0.5}
        classes, sizes = ["car"], [1]
    elif grid == "nuscenes":
        g = {"x_min": -60.0, "x_max": 60.0, "y_min": -60.0, "y_max": 60.0, "cell": 0.5}
        classes, sizes = list(NUSCENES_CLASSES), [1, 4, 3, 2]
    else:
        raise ValueError(f"unknown grid {grid!r}")
    groups, first = [], 0
    for n in sizes:
        groups.append(Group(n, [0.0] * 6, [1.0] * 6, first))
        first += n
    cfg = Config(
        grid=g, scales=4 if ms else 1, renderer="kpbev" if kp_renderer else "pointpillars",
        classes=classes, groups=groups, preset=name,
        kpbev={"rho": f32(np.float32(2.5) * np.float32(rho_k)), "rho_k": f32(rho_k)},
        preprocess={"layers": 3, "channels": 64, "rho": 2.5, "rho_k": 1.0} if pre else None,
    )
    if compact:
        cfg.block, cfg.stem_convs, cfg.stem_channels = "basic", 1, 32
        cfg.blocks, cfg.widths = [1, 1, 1, 1], [32, 48, 64, 96]
        cfg.fpn_channels, cfg.head_channels, cfg.head_convs = 64, 64, 2
    # Through the JSON: every number as the core reads it (f32).
    return Config.from_json(cfg.to_json())


def reduced(name: str) -> Config:
    """The compact preset on the reduced Astyx grid of the Rust tests (x 0..48, y -24..24)."""
    cfg = preset(name, "astyx", compact=True)
    cfg.grid.update({"x_max": 48.0, "y_min": -24.0, "y_max": 24.0})
    return cfg


# ---- the tensor list (weights.rs for_each_layer / for_each_tensor) ----
@dataclass
class Layer:
    prefix: str
    kind: str  # "conv_bn", "conv_bias", "linear_bn", "kpconv_bn"
    c_in: int
    c_out: int
    k: int = 1
    stride: int = 1


def layers(cfg: Config) -> list[Layer]:
    out: list[Layer] = []
    K = cfg.kernel_points
    rc = cfg.render_channels
    if cfg.preprocess:
        c_in = RAW_FEATURES
        for l in range(cfg.preprocess["layers"]):
            out.append(Layer(f"preprocess.{l}", "kpconv_bn", c_in, cfg.preprocess["channels"], K))
            c_in = cfg.preprocess["channels"]
    cp = cfg.point_channels()
    for i in range(cfg.scales):
        if cfg.renderer == "pointpillars":
            out.append(Layer(f"render.{i}.linear", "linear_bn", cp + 4, rc))
        else:
            out.append(Layer(f"render.{i}.linear1", "linear_bn", cp + 7, rc))
            out.append(Layer(f"render.{i}.kpconv", "kpconv_bn", rc, rc, K))
            out.append(Layer(f"render.{i}.linear2", "linear_bn", rc, rc))
    c_in = rc
    for l in range(cfg.stem_convs):
        out.append(Layer(f"backbone.stem.{l}", "conv_bn", c_in, cfg.stem_channels, 3))
        c_in = cfg.stem_channels
    for s in range(STAGES):
        c_in = cfg.stage_in(s)
        w, o = cfg.widths[s], cfg.stage_out(s)
        for b in range(cfg.blocks[s]):
            p = f"backbone.stages.{s}.blocks.{b}"
            stride = 2 if b == 0 else 1
            if b == 0:
                out.append(Layer(p + ".downsample", "conv_bn", c_in, o, 1, 2))
            if cfg.block == "basic":
                out.append(Layer(p + ".conv1", "conv_bn", c_in, w, 3, stride))
                out.append(Layer(p + ".conv2", "conv_bn", w, w, 3, 1))
            else:
                out.append(Layer(p + ".conv1", "conv_bn", c_in, w, 1, 1))
                out.append(Layer(p + ".conv2", "conv_bn", w, w, 3, stride))
                out.append(Layer(p + ".conv3", "conv_bn", w, o, 1, 1))
            c_in = o
    fc = cfg.fpn_channels
    out.append(Layer(f"fpn.lateral.{STAGES - 1}", "conv_bn", cfg.stage_out(STAGES - 1), fc, 1))
    for j in range(STAGES - 2, cfg.head_stage - 1, -1):
        out.append(Layer(f"fpn.up.{j}", "conv_bn", fc, fc, 3))
        out.append(Layer(f"fpn.lateral.{j}", "conv_bn", cfg.stage_out(j), fc, 1))
    hc = cfg.head_channels
    for g, grp in enumerate(cfg.groups):
        c_in = fc
        for t in range(cfg.head_convs):
            out.append(Layer(f"heads.{g}.tower.{t}", "conv_bn", c_in, hc, 3))
            c_in = hc
        out.append(Layer(f"heads.{g}.cls", "conv_bias", c_in, grp.classes, 3))
        out.append(Layer(f"heads.{g}.reg", "conv_bias", c_in, REG_OUTPUTS, 3))
    return out


def tensor_specs(cfg: Config) -> list[tuple[str, tuple[int, ...]]]:
    """Every tensor the model file must hold, in the core's order."""
    specs = []
    for L in layers(cfg):
        ci, co = L.c_in, L.c_out
        if L.kind == "conv_bn":
            specs.append((L.prefix + ".weight", (co, ci, L.k, L.k)))
        elif L.kind == "conv_bias":
            specs.append((L.prefix + ".weight", (co, ci, 3, 3)))
            specs.append((L.prefix + ".bias", (co,)))
        elif L.kind == "linear_bn":
            specs.append((L.prefix + ".weight", (co, ci)))
        else:
            specs.append((L.prefix + ".kernel_points", (L.k, 2)))
            specs.append((L.prefix + ".weight", (L.k, ci, co)))
        if L.kind != "conv_bias":
            for s in (".bn.weight", ".bn.bias", ".bn.running_mean", ".bn.running_var"):
                specs.append((L.prefix + s, (co,)))
    return specs


KERNEL_TABLE = Path(__file__).resolve().parents[2] / "data" / "kernel-points-2d.json"


def kernel_tables() -> dict:
    """`{K: [K, 2] float64}`: the unit-radius dispositions of `data/kernel-points-2d.json`, the
    repository's copy of `shared/reference/kernel-points-2d.json` (SPEC 3; the tests check that
    the two files agree). The Rust side (`src/model_file.rs`) embeds the same file."""
    d = json.loads(KERNEL_TABLE.read_text())["dispositions"]
    return {int(k): np.array(v, dtype=np.float64) for k, v in d.items()}


def unit_kernel(k: int) -> np.ndarray:
    """The unit-radius kernel disposition with `k` points (K = 7, 15 or 19; ValueError otherwise)."""
    tables = kernel_tables()
    if k not in tables:
        raise ValueError(f"no kernel point table for K = {k} (the tables have K = {sorted(tables)})")
    return tables[k]
