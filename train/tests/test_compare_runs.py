"""The comparisons of finished runs: only finished runs of the asked schedule count, seed means
and spreads are right, and each comparison says which way and whether the seed ranges overlap."""

import json
import math

from kpbev_train.compare_runs import comparisons, finished_runs, main, summarise


VAL = "epoch,epoch_s,val_loss,ap0.5,ap1.0,ap2.0,ap4.0,map,num_pred\n"


def run(root, name, epochs, done, ap4, m, curve=None):
    """A run folder; `curve`: `{epoch: (ap4, map)}` written as its `val.csv`."""
    d = root / name
    d.mkdir()
    (d / "summary.json").write_text(json.dumps({"epochs": epochs, "epochs_done": done}))
    (d / "best.json").write_text(json.dumps({"epoch": done - 1, "map": m,
                                             "ap": {"0.5": 0.0, "1.0": 0.0, "2.0": 0.0, "4.0": ap4}}))
    if curve is not None:
        (d / "val.csv").write_text(VAL + "".join(f"{e},60.0,4.0,0,0,0,{a},{v},10\n" for e, (a, v) in curve.items()))


def test_finished_runs_of_one_schedule_give_means_spreads_and_comparisons(tmp_path, capsys):
    for seed, (ap4, m) in enumerate([(0.40, 0.20), (0.44, 0.24), (0.42, 0.22)]):
        run(tmp_path, f"kpbev-ms-s{seed}", 60, 60, ap4, m)
    run(tmp_path, "kpbev-ss-s0", 60, 60, 0.30, 0.15)
    run(tmp_path, "kpbev-ss-s1", 60, 60, 0.50, 0.23)
    run(tmp_path, "pointpillars-ss-s0", 60, 60, 0.45, 0.26)
    run(tmp_path, "pointpillars-ms-s0", 60, 31, 0.9, 0.9)  # unfinished: left out
    run(tmp_path, "kppillars-ss-s0", 12, 12, 0.9, 0.9)  # another schedule: left out
    (tmp_path / "notes").mkdir()

    runs = finished_runs([tmp_path], 60)
    assert sorted(runs) == ["kpbev-ms", "kpbev-ss", "pointpillars-ss"]
    s = summarise(runs)
    assert s["kpbev-ms"]["seeds"] == [0, 1, 2]
    assert math.isclose(s["kpbev-ms"]["map"]["mean"], 0.22)
    assert math.isclose(s["kpbev-ms"]["map"]["std"], 0.02)
    assert math.isclose(s["kpbev-ms"]["ap4"]["mean"], 0.42)
    assert s["pointpillars-ss"]["map"]["std"] is None

    c = dict(comparisons(s))
    assert c["pointpillars: multi- vs single-scale"] is None
    kpbev = c["kpbev: multi- vs single-scale"]
    assert math.isclose(kpbev["diff"], 0.22 - 0.19) and kpbev["overlap"] and kpbev["seeds"] == (3, 2)
    vs_pp = c["kpbev-ss vs pointpillars-ss"]
    assert math.isclose(vs_pp["diff"], 0.19 - 0.26) and not vs_pp["overlap"]

    main(["--runs", str(tmp_path), "--epochs", "60", "--json", str(tmp_path / "c.json")])
    out = capsys.readouterr().out
    assert "| kpbev-ms | 0, 1, 2 | 0.4200 ± 0.0200 [0.4000–0.4400] | 0.2200 ± 0.0200 [0.2000–0.2400] |" in out
    assert "| kpbev-ss vs pointpillars-ss | -0.0700 | apart | 2 / 1 |" in out
    assert "Highest mean mAP of the finished presets: pointpillars-ss (0.2600) (best epochs); not finished:" in out
    assert json.loads((tmp_path / "c.json").read_text())["epochs"] == 60
    assert "| kpbev-ms | 0, 1, 2 | 0.4200 ± 0.0200 [0.4000–0.4400] | 0.2200 ± 0.0200 [0.2000–0.2400] | – | | |" in out


def test_the_last_epochs_mean_picks_no_epoch(tmp_path, capsys):
    # The best epoch (30) is far above the last five; their mean is what the table gives.
    curve = {e: (0.30, 0.10) for e in range(55)} | {30: (0.90, 0.60)}
    curve |= {55: (0.40, 0.20), 56: (0.42, 0.21), 57: (0.44, 0.22), 58: (0.46, 0.23), 59: (0.48, 0.24)}
    run(tmp_path, "kpbev-ss-s0", 60, 60, 0.90, 0.60, curve)
    run(tmp_path, "kpbev-ss-s1", 60, 60, 0.50, 0.30, {e: (0.50, 0.30) for e in range(60)})
    run(tmp_path, "kpbev-ss-s2", 60, 60, 0.70, 0.40)  # no curve (a record rebuilt from a card)
    gap = {e: (0.50, 0.30) for e in range(60) if e != 57}
    run(tmp_path, "pointpillars-ss-s0", 60, 60, 0.50, 0.30, gap)  # an epoch missing: no mean
    run(tmp_path, "pointpillars-ms-s0", 60, 60, 0.50, 0.30, {e: (0.52, 0.25) for e in range(60)})
    run(tmp_path, "pointpillars-ss-s1", 60, 60, 0.50, 0.30, {e: (0.44, 0.22) for e in range(60)})

    runs = finished_runs([tmp_path], 60)
    last = runs["kpbev-ss"][0]["last"]
    assert math.isclose(last["ap4"], 0.44) and math.isclose(last["map"], 0.22)
    assert runs["kpbev-ss"][2]["last"] is None and runs["pointpillars-ss"][0]["last"] is None
    s = summarise(runs)
    assert s["kpbev-ss"]["last_seeds"] == [0, 1] and s["kpbev-ss"]["seeds"] == [0, 1, 2]
    assert math.isclose(s["kpbev-ss"]["last_map"]["mean"], 0.26)
    assert math.isclose(s["kpbev-ss"]["map"]["mean"], (0.60 + 0.30 + 0.40) / 3)
    assert s["pointpillars-ss"]["last_seeds"] == [1]

    c = dict(comparisons(s, "last_map"))
    assert math.isclose(c["kpbev-ss vs pointpillars-ss"]["diff"], 0.26 - 0.22)
    assert math.isclose(c["pointpillars: multi- vs single-scale"]["diff"], 0.25 - 0.22)
    assert c["pointpillars: multi- vs single-scale"]["seeds"] == (1, 1)
    assert c["kpbev: multi- vs single-scale"] is None

    main(["--runs", str(tmp_path), "--epochs", "60"])
    out = capsys.readouterr().out
    assert "| kpbev-ss | 0, 1, 2 | 0.7000 ± 0.2000 [0.5000–0.9000] | 0.4333 ± 0.1528 [0.3000–0.6000] " \
           "| 0, 1 | 0.4700 ± 0.0424 [0.4400–0.5000] | 0.2600 ± 0.0566 [0.2200–0.3000] |" in out
    assert "| pointpillars: multi- vs single-scale | +0.0000 | overlap | 1 / 2 | +0.0300 | one seed each | 1 / 1 |" in out
    assert "kpbev-ss (0.4333 ± 0.1528 [0.3000–0.6000]) (best epochs), kpbev-ss (0.2600 ± 0.0566 [0.2200–0.3000]) (last 5 epochs)" in out


def test_the_curves_line_gives_the_tail_noise_and_the_best_epochs(tmp_path, capsys):
    # Seed 0: flat at 0.30 but for a drop to 0.20 at epoch 50 (a step of 0.10 into and out of
    # it; the epoch before the tail, 39, holds the only larger step, which is not counted).
    curve0 = {e: (0.4, 0.30) for e in range(60)} | {39: (0.4, 0.90), 50: (0.4, 0.20)}
    run(tmp_path, "kpbev-ss-s0", 60, 60, 0.5, 0.90, curve0)
    # Seed 1: a ramp of 0.001 an epoch (span 0.019 over the last 20).
    run(tmp_path, "kpbev-ss-s1", 60, 60, 0.5, 0.31, {e: (0.4, 0.25 + 0.001 * e) for e in range(60)})
    run(tmp_path, "kpbev-ms-s0", 60, 60, 0.5, 0.30)  # no curve: counts for the best epochs only
    runs = finished_runs([tmp_path], 60)
    n = runs["kpbev-ss"][0]["noise"]
    assert math.isclose(n["step"], 0.10) and n["step_epoch"] == 50 and math.isclose(n["span"], 0.10)
    assert math.isclose(runs["kpbev-ss"][1]["noise"]["span"], 0.019)
    assert runs["kpbev-ms"][0]["noise"] is None

    main(["--runs", str(tmp_path), "--epochs", "60", "--json", str(tmp_path / "c.json")])
    out = capsys.readouterr().out
    # `run` writes best.json's epoch as the last one (59).
    assert ("Best epochs of the 3 finished runs: 59–59, 3 in the last 10. Over the last 20 epochs of"
            " the 2 recorded curves the val mAP moves by up to 0.100 from one epoch to the next"
            " (kpbev-ss-s0, epoch 50) and spans 0.019–0.100.") in out
    assert json.loads((tmp_path / "c.json").read_text())["curves"]["curves"] == 2
