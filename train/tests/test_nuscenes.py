"""nuScenes through the devkit (`data/nuscenes.py`) on a dataset written by `kpbev sim`: the
loader's frames give the core's boxes (`kpbev detect --dataroot`, same model file), its ground
truth is the Rust reader's (`kpbev eval --dataroot`) and the tables' after the frame change,
the loss falls, and `train.py --dataset nuscenes` trains, validates and exports."""

import json
import math
import subprocess

import numpy as np
import torch

from kpbev_train import export
from kpbev_train.config import NUSCENES_CLASSES, preset
from kpbev_train.data import nuscenes as nd
from kpbev_train.decode import sigmoid
from kpbev_train.frame import aggregate, from_raw, pose_matrix
from kpbev_train.model import KpbevNet
from kpbev_train.train import fit_statistics, load_nuscenes, main, train_steps

# The reduced nuScenes grid (train.py --reduced): the core's backbone costs ~0.16 s a sample
# here on the 2-core dev machine, ~1 s on the full -60..60 m grid.
GRID = {"x_min": -24.0, "x_max": 24.0, "y_min": -24.0, "y_max": 24.0}


def small(name: str):
    cfg = preset(name, "nuscenes", compact=True)
    cfg.grid.update(GRID)
    return cfg


def ego_from_world(box: dict, ref) -> tuple:
    """A results box (world frame) as `(x, y, yaw)` in the ego frame of `ref`."""
    m = pose_matrix(ref)
    r, t = m[:, :3], m[:, 3]
    p = r.T @ (np.asarray(box["translation"]) - t)
    head = r.T @ pose_matrix(((0.0, 0.0, 0.0), box["rotation"]))[:, 0]
    return p[0], p[1], math.atan2(head[1], head[0])


def gap_threshold(score_maps: list, lo: int = 6, hi: int = 60, gap: float = 5e-4) -> float:
    """A score threshold at least `gap / 2` from every score of every frame, keeping `lo..hi`
    candidates of each: the candidate sets cannot differ by the two implementations' rounding."""
    top = np.sort(np.concatenate([s.ravel() for s in score_maps]))[::-1][:4 * hi * len(score_maps)]
    for a, b in zip(top[:-1], top[1:]):
        t = float(np.float32((a + b) / 2))
        if a - b >= gap and all(lo <= int((s >= t).sum()) <= hi for s in score_maps):
            return t
    raise AssertionError("no score gap to put the threshold in")


def test_loader_frames_give_the_cores_boxes(kpbev_release, sim_root, sim_nusc, tmp_path):
    """Export a random model for the nuScenes classes, run it here on the loader's frames and in
    the core on the Rust reader's (`kpbev detect --dataroot`): the same boxes, so the same
    points, velocities, RCS, time lags and reference. Samples: the first of each scene (the
    detector is reset there) and one mid-scene (sweeps streamed into the core's rings)."""
    s61, s103 = nd.scene_samples(sim_nusc, "scene-0061"), nd.scene_samples(sim_nusc, "scene-0103")
    tokens = [s61[0], s61[7], s103[0]]
    cfg = small("kpbev-ss")
    kfs = [nd.keyframe(sim_nusc, t, cfg.classes) for t in tokens]
    for kf in kfs:  # 5 sweeps per radar, oldest first, the newest the radar keyframe
        sample = sim_nusc.get("sample", kf.token)
        for ch, sweeps in zip(nd.RADAR_CHANNELS, kf.sensors):
            assert len(sweeps) == nd.NSWEEPS
            ts = [s.timestamp_us for s in sweeps]
            assert ts == sorted(ts) and ts[-1] == sim_nusc.get("sample_data", sample["data"][ch])["timestamp"]
    fit_statistics(cfg, load_nuscenes(sim_nusc, tokens, cfg))
    assert cfg.feature_std[4] < 0.5 and cfg.feature_std[2] > 0.1  # dt and v_r carry weight
    torch.manual_seed(5)
    net = KpbevNet(cfg, seed=1)
    with torch.no_grad():
        for h in net.heads:
            h.cls.bias.fill_(-0.85)
        for m in net.modules():
            if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
                m.running_var.uniform_(0.5, 2.0)
                m.running_mean.uniform_(-0.2, 0.2)
    net.eval()
    frames = [nd.frame(cfg, kf) for kf in kfs]
    with torch.no_grad():
        maps = [sigmoid(net([f])[0][0].numpy()) for f in frames]
    cfg.score_threshold = gap_threshold(maps)
    f = tmp_path / "m.safetensors"
    export.export(net, f)
    pred = tmp_path / "pred.json"
    subprocess.run([str(kpbev_release), "detect", "--model", str(f), "--dataroot", str(sim_root),
                    "--version", "v1.0-mini", "--out", str(pred)], check=True, capture_output=True)
    results = json.loads(pred.read_text())["results"]
    back = export.load(f)
    for kf, fr in zip(kfs, frames):
        assert fr.pos.shape[0] > 100
        py = back.detect(fr)
        core = results[kf.token]
        assert len(py) == len(core) > 3, kf.token
        got = np.array([[d.class_id, d.x, d.y, d.score] for d in py])
        free = np.ones(len(py), bool)
        for b in core:
            x, y, yaw = ego_from_world(b, kf.ego_to_world)
            c = cfg.classes.index(b["detection_name"])
            d = np.where(free & (got[:, 0] == c), np.hypot(got[:, 1] - x, got[:, 2] - y), np.inf)
            j = int(np.argmin(d))
            assert d[j] < 1e-3, (kf.token, b)
            assert abs(got[j, 3] - b["detection_score"]) < 1e-4
            assert abs(math.remainder(py[j].yaw - yaw, 2 * math.pi)) < 1e-3
            assert abs(py[j].length - b["size"][1]) < 1e-3 and abs(py[j].width - b["size"][0]) < 1e-3
            free[j] = False
    # The comparison tells frames apart: 4 sweeps per radar instead of 5 give other boxes.
    kf = kfs[1]
    four = aggregate(cfg, kf.sensors, kf.t_ref_us, kf.ego_to_world, sweeps_per_sensor=4)
    xy = {(round(d.x, 3), round(d.y, 3)) for d in back.detect(four)}
    assert xy != {(round(d.x, 3), round(d.y, 3)) for d in back.detect(frames[1])}


def test_training_samples_are_the_frames(sim_nusc):
    """`load_nuscenes` keeps the uncropped points for augmentation; cropped by `from_raw` they
    are exactly `aggregate`'s frame."""
    cfg = small("pointpillars-ss")
    cfg.feature_mean, cfg.feature_std = [1.0, -2.0, 0.5, 5.0, 0.1], [20.0, 15.0, 3.0, 8.0, 0.1]
    toks = nd.scene_samples(sim_nusc, "scene-0103")[3:5]
    for tok, (raw, boxes) in zip(toks, load_nuscenes(sim_nusc, toks, cfg)):
        kf = nd.keyframe(sim_nusc, tok, cfg.classes)
        want, got = nd.frame(cfg, kf), from_raw(cfg, raw)
        assert raw.shape[0] > want.pos.shape[0] > 50  # points outside the grid kept for augmentation
        for a in ("pos", "feat", "raw"):
            np.testing.assert_array_equal(getattr(got, a), getattr(want, a))
        np.testing.assert_array_equal(boxes, kf.boxes)


def tables(root, name):
    return json.loads((root / "v1.0-mini" / f"{name}.json").read_text())


def test_gt_boxes_match_the_rust_reader_and_the_tables(kpbev_release, sim_root, sim_nusc, tmp_path):
    """The loader's boxes, written back to the world frame as results, are exactly the Rust
    reader's ground truth for `kpbev eval --dataroot` on the mini_val set (per class: as many,
    AP 1 at every distance); and in the ego frame they equal the sample_annotation records
    moved by the LIDAR_TOP keyframe's ego pose, computed here from the JSON tables with plain
    matrices. (The evaluation set is all of mini_val: like the devkit, `kpbev eval` refuses
    predictions that leave a sample of the set out.)"""
    cfg = preset("pointpillars-ss", "nuscenes")
    tokens = nd.scene_samples(sim_nusc, "scene-0103")
    results, n = {}, 0
    kfs = [nd.keyframe(sim_nusc, t, cfg.classes) for t in tokens]
    for kf in kfs:
        m = pose_matrix(kf.ego_to_world)
        boxes = []
        for c, x, y, yaw, length, width in kf.boxes:
            w = m[:, :3] @ np.array([x, y, 0.0]) + m[:, 3]
            q = kf.ego_to_world[1]
            r = np.array(q) * math.cos(yaw / 2)  # q * (cos yaw/2, 0, 0, sin yaw/2)
            s = math.sin(yaw / 2)
            rot = [r[0] - q[3] * s, r[1] + q[2] * s, r[2] - q[1] * s, r[3] + q[0] * s]
            n += 1
            boxes.append({"sample_token": kf.token, "translation": w.tolist(), "size": [width, length, 1.5],
                          "rotation": rot, "velocity": [0.0, 0.0], "detection_name": cfg.classes[int(c)],
                          "detection_score": 1.0 - n * 1e-4, "attribute_name": ""})
        results[kf.token] = boxes
    pred = tmp_path / "gt-as-pred.json"
    pred.write_text(json.dumps({"meta": {"use_radar": True}, "results": results}))
    report = tmp_path / "report.json"
    subprocess.run([str(kpbev_release), "eval", "--dataroot", str(sim_root), "--version", "v1.0-mini",
                    "--eval-set", "mini_val", "--pred", str(pred), "--no-filter", "--out", str(report)],
                   check=True, capture_output=True)
    rep = json.loads(report.read_text())["classes"]
    seen = set()
    for name in NUSCENES_CLASSES:
        r = rep.get(name, {"num_gt": 0, "num_pred": 0})
        assert r["num_gt"] == r["num_pred"], name
        if r["num_gt"]:
            seen.add(name)
            assert all(abs(v - 1.0) < 1e-9 for v in r["ap"].values()), (name, r["ap"])
    assert sum(rep[c]["num_gt"] for c in seen) == n and {"car", "truck", "pedestrian"} <= seen

    # The tables, without the devkit: LIDAR_TOP keyframe -> ego pose; annotation -> category.
    lidar = {s["token"] for s in tables(sim_root, "sensor") if s["channel"] == "LIDAR_TOP"}
    lidar_cs = {c["token"] for c in tables(sim_root, "calibrated_sensor") if c["sensor_token"] in lidar}
    ref = {sd["sample_token"]: sd["ego_pose_token"] for sd in tables(sim_root, "sample_data")
           if sd["is_key_frame"] and sd["calibrated_sensor_token"] in lidar_cs}
    poses = {p["token"]: p for p in tables(sim_root, "ego_pose")}
    cat = {c["token"]: c["name"] for c in tables(sim_root, "category")}
    inst = {i["token"]: cat[i["category_token"]] for i in tables(sim_root, "instance")}
    anns = tables(sim_root, "sample_annotation")
    detection = {"vehicle.car": "car", "vehicle.truck": "truck", "human.pedestrian.adult": "pedestrian"}
    for kf in kfs:
        p = poses[ref[kf.token]]
        rot = pose_matrix((p["translation"], p["rotation"]))[:, :3]
        want = []
        for a in anns:
            if a["sample_token"] != kf.token:
                continue
            assert inst[a["instance_token"]] in detection  # the simulator's three categories
            c = rot.T @ (np.array(a["translation"]) - np.array(p["translation"]))
            head = rot.T @ pose_matrix(((0, 0, 0), a["rotation"]))[:, 0]
            want.append([cfg.classes.index(detection[inst[a["instance_token"]]]), c[0], c[1],
                         math.atan2(head[1], head[0]), a["size"][1], a["size"][0]])
        want = np.asarray(want).reshape(-1, 6)
        assert kf.boxes.shape == want.shape
        cols = [0, 1, 2, 4, 5]
        np.testing.assert_allclose(kf.boxes[:, cols], want[:, cols], rtol=0, atol=1e-9)
        assert np.all(np.abs(np.remainder(kf.boxes[:, 3] - want[:, 3] + math.pi, 2 * math.pi) - math.pi) < 1e-9)


def test_loss_falls_on_simulated_nuscenes(sim_nusc):
    torch.manual_seed(0)
    cfg = small("kpbev-ss")
    toks = nd.scene_samples(sim_nusc, "scene-0061")[10:12]
    data = load_nuscenes(sim_nusc, toks, cfg)
    inside = [b for _, boxes in data for b in boxes if abs(b[1]) < 24 and abs(b[2]) < 24]
    assert len(inside) >= 4
    fit_statistics(cfg, data)
    net = KpbevNet(cfg, seed=0)
    losses = train_steps(net, data, steps=8, lr=2e-3)
    assert all(math.isfinite(v) for v in losses)
    assert losses[-1] < 0.8 * losses[0], losses


def test_train_cli_on_simulated_nuscenes(sim_root, tmp_path):
    """`train.py --dataset nuscenes`: the devkit's mini split, statistics fitted, two augmented
    steps, the val loss, and an exported model for the nuScenes classes."""
    run = tmp_path / "run"
    try:
        main(["--dataset", "nuscenes", "--dataroot", str(sim_root), "--version", "v1.0-mini",
              "--preset", "pointpillars-ss", "--compact", "--reduced", "--epochs", "1", "--batch", "2",
              "--max-steps", "2", "--val-limit", "2", "--threads", "1", "--out", str(run),
              "--export", str(tmp_path / "m.safetensors")])
    finally:
        torch.use_deterministic_algorithms(False)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["split"] == "devkit mini_train / mini_val"
    assert (summary["train_scenes"], summary["val_scenes"]) == (["scene-0061"], ["scene-0103"])
    assert math.isfinite(summary["val_loss"]) and summary["val_loss"] > 0
    rows = (run / "log.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 + 1
    net = export.load(tmp_path / "m.safetensors")
    assert net.cfg.classes == NUSCENES_CLASSES and net.cfg.grid["x_min"] == -24.0
    assert net.cfg.feature_std != [1.0] * 5 and net.cfg.groups[0].reg_std != [1.0] * 6


def test_scene_split(sim_nusc):
    """The devkit's lists for the known versions, else the last fifth of the scenes by name."""
    assert nd.scene_split(sim_nusc, "v1.0-trainval") == (["scene-0061"], ["scene-0103"], "devkit train / val")
    tr, va, how = nd.scene_split(sim_nusc, "v1.0-sim")
    assert (tr, va) == (["scene-0061"], ["scene-0103"]) and how == "by name: last 1 of 2 scenes as val"
