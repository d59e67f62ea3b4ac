"""Training on Astyx HiRes2019 or nuScenes (SPEC 8; issue 3 items 2, 3 and 7): targets, focal + smooth-L1,
AdamW with a one-cycle schedule, augmentation (flip y, rotation +-22.5 deg about the ego origin,
scale 0.95-1.05, points and boxes together), tqdm progress, a CSV log, a checkpoint per epoch
and `--resume`; seeded and deterministic on the CPU; CUDA when present; DistributedDataParallel
when launched by `torchrun` (gloo on the CPU, NCCL on CUDA). Exports the model file at the end.

    cd train && ../.venv/bin/python -m kpbev_train.train --preset kpbev-ms --compact \\
        --epochs 3 --out ../out/kpbev-ms --export ../models/astyx-kpbev-ms.safetensors
    ../.venv/bin/python -m kpbev_train.train --dataset nuscenes --dataroot DIR --version v1.0-mini ...

Astyx split (the issue's): train = frames 000000-000319, val = 000320-000399. nuScenes: the
devkit's scene split (`data/nuscenes.py` `scene_split`), on the nuScenes grid (-60..60 m).

A sample is `(points, boxes)`: Astyx points `[n, 4]` in the sensor frame (one sweep, dt = 0);
nuScenes points `[n, 5]` = the raw features `[x, y, v_r, rcs, dt]` of all sweeps already in
the reference ego frame (`aggregate(..., crop=False)`), cropped after augmentation."""

from __future__ import annotations

import argparse
import copy
import csv
import hashlib
import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from . import export as export_mod
from .config import Config, preset
from .data import astyx
from .data import nuscenes as nusc_data
from .frame import from_raw, single_sweep
from .loss import detection_loss
from .model import KpbevNet
from .targets import raw_targets, targets

CLASS_MAP = {"Car": "car"}


def load_astyx(root: Path, frames, cfg: Config) -> list:
    """`[(points [n, 4], boxes [m, 6] (class, x, y, yaw, length, width))]`."""
    out = []
    for i in frames:
        pts = astyx.read_points(root, i)
        boxes = []
        for b in astyx.read_boxes(root, i):
            name = CLASS_MAP.get(b.cls)
            if name in cfg.classes:
                boxes.append([cfg.classes.index(name), b.x, b.y, b.yaw, b.length, b.width])
        out.append((pts, np.asarray(boxes, np.float64).reshape(-1, 6)))
    return out


def load_nuscenes(nusc, tokens, cfg: Config, filters: str = "default") -> list:
    """`[(raw points [n, 5] in the reference ego frame, boxes [m, 6])]` of the sample `tokens`.
    Points that no augmentation can bring into the grid (farther than its corners / 0.95) are
    dropped here; the rest are cropped by `to_frame`."""
    g = cfg.grid
    reach = max(math.hypot(x, y) for x in (g["x_min"], g["x_max"]) for y in (g["y_min"], g["y_max"])) / 0.95 + 1.0
    out = []
    for tok in tokens:
        kf = nusc_data.keyframe(nusc, tok, cfg.classes, filters)
        raw = nusc_data.frame(cfg, kf, crop=False).raw
        out.append((raw[np.hypot(raw[:, 0], raw[:, 1]) <= reach], kf.boxes))
    return out


def to_frame(cfg: Config, points: np.ndarray):
    """The network input of a sample's points (see the module docs for the two layouts)."""
    return single_sweep(cfg, points) if points.shape[1] == 4 else from_raw(cfg, points)


def augment(points: np.ndarray, boxes: np.ndarray, rng: np.random.Generator):
    """Flip y, rotate about the ego origin, scale: the same rigid change of points and boxes."""
    p = points.astype(np.float64).copy()
    b = boxes.copy()
    if rng.random() < 0.5:
        p[:, 1] = -p[:, 1]
        b[:, 2] = -b[:, 2]
        b[:, 3] = -b[:, 3]
    th = rng.uniform(-math.radians(22.5), math.radians(22.5))
    c, s = math.cos(th), math.sin(th)
    x, y = p[:, 0].copy(), p[:, 1].copy()
    p[:, 0], p[:, 1] = c * x - s * y, s * x + c * y
    bx, by = b[:, 1].copy(), b[:, 2].copy()
    b[:, 1], b[:, 2] = c * bx - s * by, s * bx + c * by
    b[:, 3] = np.arctan2(np.sin(b[:, 3] + th), np.cos(b[:, 3] + th))
    k = rng.uniform(0.95, 1.05)
    p[:, :2] *= k
    b[:, 1:3] *= k
    b[:, 4:6] *= k
    return p.astype(np.float32), b


def fit_statistics(cfg: Config, data: list) -> None:
    """Feature mean/std over the training points in the grid, and regression statistics over the
    positive head cells, written into `cfg` (so the exported file carries them)."""
    frames = [to_frame(cfg, p) for p, _ in data]
    raw = np.concatenate([f.raw for f in frames], 0).astype(np.float64)
    mean, std = raw.mean(0), raw.std(0)
    std = np.where(std < 1e-6, 1.0, std)
    cfg.feature_mean = [float(np.float32(v)) for v in mean]
    cfg.feature_std = [float(np.float32(v)) for v in std]
    for gi, g in enumerate(cfg.groups):
        vals = []
        for _, boxes in data:
            _, reg, pos = raw_targets(cfg, boxes)
            vals.append(reg[gi * 6:(gi + 1) * 6][:, pos[gi]].T)
        v = np.concatenate(vals, 0) if vals else np.zeros((0, 6))
        if len(v) > 1:
            m, s = v.mean(0), v.std(0)
            g.reg_mean = [float(np.float32(x)) for x in m]
            g.reg_std = [float(np.float32(max(x, 1e-3))) for x in s]


def make_batch(cfg: Config, samples: list, device) -> tuple:
    frames, cls_t, reg_t, pos_t = [], [], [], []
    for pts, boxes in samples:
        frames.append(to_frame(cfg, pts))
        c, r, p = targets(cfg, boxes)
        cls_t.append(c)
        reg_t.append(r)
        pos_t.append(p)
    t = lambda a, dt=torch.float32: torch.as_tensor(np.stack(a), dtype=dt, device=device)  # noqa: E731
    return frames, t(cls_t), t(reg_t), t(pos_t, torch.bool)


def step(net, opt, batch, sched=None) -> dict:
    frames, cls_t, reg_t, pos_t = batch
    cls, reg = net(frames)
    losses = detection_loss(cls, reg, cls_t, reg_t, pos_t)
    opt.zero_grad(set_to_none=True)
    losses["loss"].backward()
    torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
    opt.step()
    if sched is not None:
        sched.step()
    return {k: float(v.detach()) for k, v in losses.items()}


def train_steps(net: KpbevNet, samples: list, steps: int, lr: float = 1e-3) -> list:
    """A few steps on one fixed mini-batch (the smoke test): the losses."""
    net.train()
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    batch = make_batch(net.cfg, samples, next(net.parameters()).device)
    return [step(net, opt, batch)["loss"] for _ in range(steps)]


@torch.no_grad()
def evaluate_loss(net, cfg, data, batch_size, device, limit=None) -> float:
    net.eval()
    tot, n = 0.0, 0
    items = data[:limit] if limit else data
    for i in range(0, len(items), batch_size):
        frames, c, r, p = make_batch(cfg, items[i:i + batch_size], device)
        cls, reg = net(frames)
        tot += float(detection_loss(cls, reg, c, r, p)["loss"]) * len(frames)
        n += len(frames)
    net.train()
    return tot / max(n, 1)


def write_atomic(path: Path, text: str) -> None:
    """Writes `path` aside and renames it, so that a run stopped mid-write keeps the old file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def schedule(a, steps_per_epoch: int) -> dict:
    """What fixes a run's one-cycle schedule and optimizer: a checkpoint resumes only under the
    same values (a resumed scheduler keeps its own length, whatever `--epochs` says)."""
    return {"epochs": a.epochs, "steps_per_epoch": steps_per_epoch, "batch": a.batch, "lr": a.lr,
            "weight_decay": a.weight_decay}


def check_resume(ckpt: dict, want: dict, path: Path) -> None:
    """Refuses (SystemExit) to resume checkpoint `ckpt` under another schedule than its own:
    `schedule()` where the checkpoint stores it, else (older checkpoints) the scheduler's length."""
    have = ckpt.get("schedule")
    if have is None:
        have = {"total_steps": ckpt["sched"]["total_steps"]}
        want = {"total_steps": max(want["epochs"] * want["steps_per_epoch"], 1)}
    if have != want:
        raise SystemExit(f"{path}: a run of {have} cannot resume as {want}: "
                         "give it its own --epochs / --batch / --lr, or another --out")


class ValBest:
    """Per-epoch val AP by the Rust core (`evaluate.core_ap`), logged to `val.csv`; the model file
    of the epoch with the best car mAP is kept as `best.safetensors` (with `best.json`), also across
    `--resume`. Only the val split is read, and only to pick the epoch (issue 14)."""

    COLUMNS = ["epoch", "epoch_s", "val_loss", "ap0.5", "ap1.0", "ap2.0", "ap4.0", "map", "num_pred"]

    def __init__(self, out: Path, resume: bool):
        self.out, self.path = out, out / "best.safetensors"
        self.csv = out / "val.csv"
        self.epoch, self.map = -1, -1.0
        meta = out / "best.json"
        if resume and meta.exists():
            b = json.loads(meta.read_text())
            self.epoch, self.map = b["epoch"], b["map"]
        if not (resume and self.csv.exists()):
            self.csv.write_text(",".join(self.COLUMNS) + "\n")

    def update(self, net, epoch: int, root: Path, frames: str, epoch_s: float, val_loss: float) -> dict:
        from .evaluate import core_ap

        last = self.out / "last.safetensors"
        m = copy.deepcopy(net).cpu().eval()
        export_mod.export(m, last, "F32")
        car = core_ap(last, root, frames, self.out / "eval")
        row = [epoch, f"{epoch_s:.1f}", f"{val_loss:.5f}"] + [f"{car['ap'][k]:.4f}" for k in ("0.5", "1.0", "2.0", "4.0")]
        row += [f"{car['map']:.4f}", car["num_pred"]]
        with open(self.csv, "a") as f:
            f.write(",".join(str(v) for v in row) + "\n")
        if car["map"] > self.map:
            self.epoch, self.map = epoch, car["map"]
            tmp = self.path.with_name(self.path.name + ".tmp")
            shutil.copyfile(last, tmp)
            os.replace(tmp, self.path)
            write_atomic(self.out / "best.json", json.dumps({"epoch": epoch, "map": car["map"], "ap": car["ap"],
                                                             "num_pred": car["num_pred"]}, indent=1))
        return car


def param_digest(net) -> str:
    """SHA-256 of every parameter's bytes (DDP ranks must agree after each step)."""
    h = hashlib.sha256()
    for _, p in net.named_parameters():
        h.update(p.detach().cpu().numpy().tobytes())
    return h.hexdigest()


def parse_range(s: str) -> range:
    a, b = s.split("..")
    return range(int(a), int(b))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="train a kpbev preset on Astyx HiRes2019 or nuScenes")
    ap.add_argument("--preset", default="kpbev-ms")
    ap.add_argument("--compact", action="store_true", help="the compact backbone (basic blocks)")
    ap.add_argument("--reduced", action="store_true",
                    help="the reduced grid of the tests (Astyx x 0..48, y -24..24; nuScenes -24..24 both ways)")
    ap.add_argument("--dataset", default="astyx", choices=["astyx", "nuscenes"])
    ap.add_argument("--astyx", type=Path, default=None)
    ap.add_argument("--dataroot", type=Path, default=None, help="nuScenes root (with <version>/*.json)")
    ap.add_argument("--version", default="v1.0-mini", help="nuScenes version")
    ap.add_argument("--train-frames", default="0..320")
    ap.add_argument("--val-frames", default="320..400")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--weight-decay", type=float, default=1e-2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    ap.add_argument("--max-steps", type=int, default=0, help="stop an epoch after this many steps (timing)")
    ap.add_argument("--val-limit", type=int, default=0, help="val frames used for the val loss (0: all)")
    ap.add_argument("--out", type=Path, required=True, help="run folder: log.csv, checkpoints")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--export", type=Path, default=None)
    ap.add_argument("--export-dtype", default="F32", choices=["F32", "F16"])
    ap.add_argument("--val-ap", action="store_true",
                    help="after every epoch, the val car AP by the Rust core (target/release/kpbev) into "
                         "val.csv; best.safetensors keeps the epoch of the best mAP, and --export ships it")
    a = ap.parse_args(argv)

    from tqdm import tqdm

    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0"))) if torch.cuda.is_available() else torch.device("cpu")
    if world > 1:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    if device.type == "cpu":
        torch.use_deterministic_algorithms(True, warn_only=True)
    split = {}
    if a.dataset == "astyx":
        root = a.astyx or astyx.default_root()
        if root is None:
            raise SystemExit("the Astyx dataset is absent (set KPBEV_DATASETS or pass --astyx)")
    elif a.dataroot is None:
        raise SystemExit("--dataset nuscenes needs --dataroot DIR")
    if a.val_ap and a.dataset != "astyx":
        raise SystemExit("--val-ap evaluates on Astyx only (kpbev eval --astyx)")
    if a.val_ap and a.export_dtype != "F32":
        raise SystemExit("--val-ap measures and exports the F32 file of the best epoch: --export-dtype F32 only")
    a.out.mkdir(parents=True, exist_ok=True)
    ckpt_path = a.out / "checkpoint.pt"

    cfg = preset(a.preset, a.dataset, compact=a.compact)
    if a.dataset == "astyx":
        if a.reduced:
            cfg.grid.update({"x_max": 48.0, "y_min": -24.0, "y_max": 24.0})
        train_data = load_astyx(root, parse_range(a.train_frames), cfg)
        val_data = load_astyx(root, parse_range(a.val_frames), cfg)
    else:
        if a.reduced:
            cfg.grid.update({"x_min": -24.0, "x_max": 24.0, "y_min": -24.0, "y_max": 24.0})
        nusc = nusc_data.open_dataset(a.dataroot, a.version)
        tr, va, how = nusc_data.scene_split(nusc, a.version)
        split = {"train_scenes": tr, "val_scenes": va, "split": how}
        tokens = lambda scenes: [t for sc in scenes for t in nusc_data.scene_samples(nusc, sc)]  # noqa: E731
        train_data = load_nuscenes(nusc, tokens(tr), cfg)
        val_data = load_nuscenes(nusc, tokens(va), cfg)
        if rank == 0:
            print(f"nuScenes {a.version}: {how}; {len(train_data)} train / {len(val_data)} val samples", flush=True)
    start_epoch = 0
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False) if a.resume and ckpt_path.exists() else None
    if a.resume and ckpt is None and (a.out / "summary.json").exists():
        raise SystemExit(f"--resume: {a.out} holds a run's results (summary.json) but no checkpoint.pt: "
                         "move them away or give another --out")
    if ckpt is not None:
        cfg = Config.from_json(ckpt["config"])
    else:
        fit_statistics(cfg, train_data)
    net = KpbevNet(cfg, seed=a.seed).to(device)
    per_rank = len(train_data) // world
    steps_per_epoch = per_rank // a.batch
    if a.max_steps:
        steps_per_epoch = min(steps_per_epoch, a.max_steps)
    opt = torch.optim.AdamW(net.parameters(), lr=a.lr, weight_decay=a.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=a.lr, total_steps=max(a.epochs * steps_per_epoch, 1),
                                                pct_start=0.3)
    if ckpt is not None:
        check_resume(ckpt, schedule(a, steps_per_epoch), ckpt_path)
        net.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optim"])
        sched.load_state_dict(ckpt["sched"])
        start_epoch = ckpt["epoch"] + 1
        if rank == 0 and "summary" in ckpt:
            # A run stopped between its checkpoint and its summary: the summary catches up.
            write_atomic(a.out / "summary.json", json.dumps(ckpt["summary"], indent=1))
    resumed = ckpt is not None
    model = net
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(net)
    log_path = a.out / "log.csv"
    new_log = not (resumed and log_path.exists())
    log = open(log_path, "w" if new_log else "a", newline="")
    writer = csv.writer(log)
    if new_log and rank == 0:
        writer.writerow(["epoch", "step", "loss", "cls", "reg", "lr", "elapsed_s", "val_loss"])
    best = ValBest(a.out, resumed) if a.val_ap and rank == 0 else None
    t_start = time.time()
    sync = []  # under DDP, per step: this rank's samples, its loss and its parameters' digest
    for epoch in range(start_epoch, a.epochs):
        rng = np.random.default_rng([a.seed, epoch])
        order = rng.permutation(len(train_data))[: per_rank * world]
        mine = order[rank::world]
        t_epoch = time.time()
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch}", disable=rank != 0, mininterval=5)
        for s in bar:
            idx = mine[s * a.batch:(s + 1) * a.batch]
            samples = []
            for j in idx:
                arng = np.random.default_rng([a.seed, epoch, int(j)])
                samples.append(augment(*train_data[j], arng))
            batch = make_batch(cfg, samples, device)
            frames, c, r, p = batch
            cls, reg = model(frames)
            losses = detection_loss(cls, reg, c, r, p)
            opt.zero_grad(set_to_none=True)
            losses["loss"].backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
            opt.step()
            sched.step()
            vals = {k: float(v.detach()) for k, v in losses.items()}
            if world > 1:
                sync.append({"epoch": epoch, "step": s, "samples": [int(j) for j in idx], "loss": vals["loss"],
                             "params_sha256": param_digest(net)})
            bar.set_postfix(loss=f"{vals['loss']:.3f}")
            if rank == 0:
                writer.writerow([epoch, s, f"{vals['loss']:.5f}", f"{vals['cls']:.5f}", f"{vals['reg']:.5f}",
                                 f"{sched.get_last_lr()[0]:.6g}", f"{time.time() - t_start:.1f}", ""])
                log.flush()
        epoch_s = time.time() - t_epoch
        if rank == 0:
            val = evaluate_loss(net, cfg, val_data, a.batch, device, a.val_limit or None)
            writer.writerow([epoch, "end", "", "", "", "", f"{time.time() - t_start:.1f}", f"{val:.5f}"])
            log.flush()
            msg = f"epoch {epoch}: {epoch_s:.1f} s for {steps_per_epoch} steps, val loss {val:.4f}"
            if best is not None:
                car = best.update(net, epoch, root, a.val_frames, epoch_s, val)
                msg += f", val car AP4.0 {car['ap']['4.0']:.4f} mAP {car['map']:.4f} (best {best.map:.4f} at {best.epoch})"
            print(msg, flush=True)
            # Written aside and renamed, so a run stopped mid-save keeps its previous checkpoint.
            summary = {"preset": a.preset, "compact": a.compact, "epochs_done": epoch + 1, "epochs": a.epochs,
                       "last_epoch_s": epoch_s, "wall_s": time.time() - t_start, "val_loss": val,
                       "threads": torch.get_num_threads(), "device": str(device), "world": world,
                       "dataset": a.dataset, **split}
            tmp = ckpt_path.with_suffix(".pt.tmp")
            torch.save({"model": net.state_dict(), "optim": opt.state_dict(), "sched": sched.state_dict(),
                        "epoch": epoch, "config": cfg.to_json(), "epoch_s": epoch_s,
                        "schedule": schedule(a, steps_per_epoch), "summary": summary}, tmp)
            os.replace(tmp, ckpt_path)
            write_atomic(a.out / "summary.json", json.dumps(summary, indent=1))
    log.close()
    if world > 1:
        (a.out / f"sync.rank{rank}.json").write_text(json.dumps(sync, indent=1))
    if rank == 0 and a.export:
        if best is not None and best.path.exists():
            shutil.copyfile(best.path, a.export)
            print(f"exported {a.export} (epoch {best.epoch}, val car mAP {best.map:.4f})")
        else:
            net.eval()
            export_mod.export(net.cpu(), a.export, a.export_dtype)
            print(f"exported {a.export}")
    if world > 1:
        torch.distributed.destroy_process_group()


if __name__ == "__main__":
    main()
