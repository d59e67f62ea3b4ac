"""Training: targets, augmentation and a few steps on a fixed mini-batch whose loss falls."""

import math

import numpy as np
import torch

from kpbev_train.config import preset, reduced
from kpbev_train.model import KpbevNet
from kpbev_train.positives import positives_per_box
from kpbev_train.targets import head_centres, raw_targets
from kpbev_train.train import augment, fit_statistics, load_astyx, train_steps


def test_targets_mark_cells_inside_the_box():
    cfg = reduced("pointpillars-ss")
    cx, cy = head_centres(cfg)
    # A 4.5 x 1.8 car at a head-cell centre, heading along x.
    x, y = float(cx[5, 7]), float(cy[5, 7])
    cls, reg, pos = raw_targets(cfg, np.array([[0, x, y, 0.0, 4.5, 1.8]]))
    assert cls[0, 5, 7] == 1 and pos[0].sum() == cls[0].sum() == 3  # 3 cells of 2 m along x
    assert reg[2, 5, 7] == 0.0 and math.isclose(reg[5, 5, 7], math.log(4.5), rel_tol=1e-6)
    assert math.isclose(reg[2, 5, 8], -2.0, rel_tol=1e-6)  # dx from the next cell's centre


def test_a_nearer_box_of_another_class_takes_the_cell():
    cfg = preset("kpbev-ss", grid="nuscenes")
    cx, cy = head_centres(cfg)
    x, y = float(cx[40, 40]), float(cy[40, 40])
    g = cfg.groups[1]  # four classes in one head
    a, b = g.first_class, g.first_class + 1
    # Two overlapping boxes of two classes of the group: b's centre is nearer cell (40, 40).
    cls, reg, pos = raw_targets(cfg, np.array([[a, x - 1.5, y, 0.0, 6.0, 3.0], [b, x + 0.2, y, 0.0, 6.0, 3.0]]))
    assert cls[b, 40, 40] == 1 and cls[a, 40, 40] == 0
    assert cls[:, pos[1]].sum(0).max() == 1  # every positive cell is positive for one class
    assert math.isclose(reg[1 * 6 + 2, 40, 40], 0.2, abs_tol=1e-5)  # to b's centre, not a's
    # The other order of the boxes gives the same targets.
    cls2, reg2, pos2 = raw_targets(cfg, np.array([[b, x + 0.2, y, 0.0, 6.0, 3.0], [a, x - 1.5, y, 0.0, 6.0, 3.0]]))
    assert np.array_equal(cls, cls2) and np.array_equal(reg, reg2) and np.array_equal(pos, pos2)


def test_positives_per_box_counts_the_cells_a_box_owns():
    cfg = preset("kpbev-ss")
    cx, cy = head_centres(cfg)
    x, y = float(cx[5, 7]), float(cy[5, 7])
    # At a cell centre along x: 3 cells (2 m apart, 4.5 m long). Centred between two rows of
    # cells, 1.8 m wide: the rows are 1 m from its axis, none inside. The first box's
    # neighbour, overlapping its cells, nearer to one of them: takes it.
    boxes = np.array([[0, x, y, 0.0, 4.5, 1.8], [0, x, y + 21.0, 0.0, 4.5, 1.8], [0, x + 2.9, y, 0.0, 4.5, 1.8]])
    assert list(positives_per_box(cfg, boxes)) == [2, 0, 2]
    assert list(positives_per_box(cfg, boxes[:1])) == [3]


def test_augment_moves_points_and_boxes_together():
    rng = np.random.default_rng(1)
    pts = np.array([[20.0, 3.0, 1.0, 40.0], [21.0, 3.0, 0.0, 45.0]], np.float32)
    boxes = np.array([[0, 20.0, 3.0, 0.3, 4.0, 2.0]])
    for _ in range(10):
        p, b = augment(pts, boxes, rng)
        assert np.allclose(p[0, :2], b[0, 1:3], atol=1e-4)  # the point at the centre stays there
        d = p[1, :2] - p[0, :2]
        assert 0.95 - 1e-4 <= np.hypot(*d) <= 1.05 + 1e-4
        assert abs(b[0, 4] / 4.0 - np.hypot(*d)) < 1e-4  # the same scale


def test_loss_falls_on_a_fixed_mini_batch(astyx_root):
    torch.manual_seed(0)
    cfg = reduced("kpbev-ss")
    data = load_astyx(astyx_root, range(0, 2), cfg)
    fit_statistics(cfg, data)
    net = KpbevNet(cfg, seed=0)
    losses = train_steps(net, data, steps=8, lr=2e-3)
    assert all(math.isfinite(v) for v in losses)
    assert losses[-1] < 0.8 * losses[0], losses


def test_ddp_two_cpu_processes(repo, astyx_root, tmp_path):
    """torchrun with 2 gloo processes on the CPU: two steps each on different frames, rank 0 logs,
    checkpoints and exports; after every step both ranks hold the same parameters (DDP averaged
    the gradients), though their own losses differ."""
    import json
    import os
    import subprocess
    import sys

    from kpbev_train import export

    env = dict(os.environ, PYTHONPATH=str(repo / "train"), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "kpbev_train.train", "--preset", "pointpillars-ss", "--compact", "--reduced", "--epochs", "1",
           "--batch", "1", "--threads", "1", "--train-frames", "0..4", "--val-frames", "320..321",
           "--out", str(tmp_path / "run"), "--export", str(tmp_path / "m.safetensors")]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    rows = (tmp_path / "run" / "log.csv").read_text().splitlines()
    assert rows[0].startswith("epoch,step,loss") and len(rows) == 1 + 2 + 1  # 4 frames / 2 ranks / batch 1
    net = export.load(tmp_path / "m.safetensors")
    assert net.cfg.grid["x_max"] == 48.0
    r0, r1 = (json.loads((tmp_path / "run" / f"sync.rank{r}.json").read_text()) for r in (0, 1))
    assert len(r0) == len(r1) == 2
    assert not {j for st in r0 for j in st["samples"]} & {j for st in r1 for j in st["samples"]}
    assert all(a["loss"] != b["loss"] for a, b in zip(r0, r1))
    assert [st["params_sha256"] for st in r0] == [st["params_sha256"] for st in r1]
    assert r0[0]["params_sha256"] != r0[1]["params_sha256"]


def test_training_is_deterministic_on_the_cpu(astyx_root):
    def run():
        torch.manual_seed(3)
        cfg = reduced("pointpillars-ss")
        data = load_astyx(astyx_root, range(10, 12), cfg)
        fit_statistics(cfg, data)
        net = KpbevNet(cfg, seed=3)
        return train_steps(net, data, steps=3), [p.detach().clone() for p in net.parameters()]

    (l1, p1), (l2, p2) = run(), run()
    assert l1 == l2
    assert all(torch.equal(a, b) for a, b in zip(p1, p2))


def test_fast_step_keeps_the_losses(repo, astyx_root, tmp_path):
    """Issue 14's faster step (sparse KPConv sums, the anchor-only stem backward, top-k
    neighbours, an NCHW scatter) computes what the old path did: the first loss within 1e-4 and the
    first 20 losses of a fixed seed within 1e-3 relative of the old path's (recorded in
    tests/data/old-path-losses.json). Summation order differs, and AdamW turns the rounding of
    tiny gradients into full-size steps, so the curves drift apart slowly: measured 1.3e-4
    (pointpillars-ss) and 6.2e-4 (kppillarsbev-ms) at most."""
    import csv
    import json

    from kpbev_train import train

    ref = json.loads((repo / "train" / "tests" / "data" / "old-path-losses.json").read_text())
    for name, want in ref["losses"].items():
        out = tmp_path / name
        train.main(["--preset", name, "--astyx", str(astyx_root), "--out", str(out), *ref["args"]])
        got = [float(r["loss"]) for r in csv.DictReader(open(out / "log.csv")) if r["step"] != "end"]
        assert len(got) == len(want) == 20
        assert math.isclose(got[0], want[0], rel_tol=1e-4), (name, got[0], want[0])
        worst = max(abs(g - w) / abs(w) for g, w in zip(got, want))
        assert worst < 1e-3, (name, worst, got, want)


def test_gpu_all_smoke(repo, astyx_root, tmp_path):
    """`train/gpu-all.sh --smoke`: one step of every preset with both backbones on the CPU, each
    exported as a model file that reads back with its tensors, and the JSON summary."""
    import json
    import subprocess

    from kpbev_train import export
    from kpbev_train.config import PRESETS
    from kpbev_train.gpu_all import EVAL_S, plan_epochs

    subprocess.run(["bash", str(repo / "train" / "gpu-all.sh"), "--smoke", "--out", str(tmp_path),
                    "--astyx", str(astyx_root)], check=True, capture_output=True)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert [(j["preset"], j["backbone"]) for j in s["jobs"]] == \
        [(p, b) for b in ("compact", "paper") for p in PRESETS]
    for j in s["jobs"]:
        tensors, meta = export.read_safetensors((tmp_path / j["model"]).read_bytes())
        assert tensors and "kpbev.config" in meta
    # The schedule fits the budget: 100 s of a 50 ms step with the evaluation of every epoch.
    assert plan_epochs(100.0, 50.0, True) == int(100 // (0.05 * 80 * 1.1 + EVAL_S))
    assert plan_epochs(1.0, 1000.0, False) == 1


def test_plot_runs_reads_resumed_logs(tmp_path):
    """plot_runs: a resumed run's repeated steps count once (the last row), and every preset with
    a run gets its PNG plus the summary."""
    from kpbev_train import plot_runs

    run = tmp_path / "runs" / "kpbev-ss-s0"
    run.mkdir(parents=True)
    (run / "log.csv").write_text("epoch,step,loss,cls,reg,lr,elapsed_s,val_loss\n"
                                 "0,0,5.0,,,,,\n0,1,9.0,,,,,\n0,end,,,,,,4.0\n0,1,3.0,,,,,\n1,0,2.0,,,,,\n")
    (run / "val.csv").write_text("epoch,epoch_s,val_loss,ap0.5,ap1.0,ap2.0,ap4.0,map,num_pred\n"
                                 "0,1.0,4.0,0,0.1,0.2,0.3,0.15,10\n1,1.0,3.0,0,0.2,0.3,0.4,0.225,10\n")
    (run / "summary.json").write_text('{"epochs_done": 2, "epochs": 60}')
    r = plot_runs.read_run(run)
    assert r["loss"] == {0: 4.0, 1: 2.0} and [v["map"] for v in r["val"]] == [0.15, 0.225]
    plot_runs.main(["--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "plots")])
    assert (tmp_path / "plots" / "kpbev-ss.png").stat().st_size > 10_000
    assert (tmp_path / "plots" / "summary.png").exists()


def test_card_lists_every_seed(tmp_path):
    """card: one row per run with its best epoch's AP and the file's SHA-256."""
    import hashlib
    import json

    from kpbev_train import card

    runs = []
    for seed, m in ((0, 0.25), (1, 0.5)):
        run = tmp_path / f"kpbev-ss-s{seed}"
        run.mkdir()
        (run / "log.csv").write_text("epoch,step,loss,cls,reg,lr,elapsed_s,val_loss\n0,0,5.0,,,,,\n")
        (run / "val.csv").write_text("epoch,epoch_s,val_loss,ap0.5,ap1.0,ap2.0,ap4.0,map,num_pred\n"
                                     f"0,1800.0,4.0,0,0.1,0.2,0.3,{m},10\n")
        (run / "summary.json").write_text(json.dumps({"epochs_done": 1, "epochs": 60}))
        ap = {"0.5": 0.0, "1.0": 0.1, "2.0": 0.2, "4.0": 0.3}
        (run / "best.json").write_text(json.dumps({"epoch": 0, "map": m, "ap": ap, "num_pred": 10}))
        runs.append(run)
    model = tmp_path / "m.safetensors"
    model.write_bytes(b"abc")
    text = card.card(model, runs)
    assert "| kpbev-ss-s1 | 1 of 60 | 0.50 h | 0 | 0.0000 | 0.1000 | 0.2000 | 0.3000 | 0.5000 |" in text
    assert hashlib.sha256(b"abc").hexdigest() in text
