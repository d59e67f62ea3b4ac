"""Run records (`record.py`) and shipping (`ship.py`): a record keeps what plots, cards and
comparisons read; a live run folder is read before the record of the same run; a record
without a curve is drawn as a point; ship measures the file again and refuses a mismatch."""

import json
import shutil

import pytest

from kpbev_train import compare_runs, plot_runs, record, ship

VAL = "epoch,epoch_s,val_loss,ap0.5,ap1.0,ap2.0,ap4.0,map,num_pred\n"


def fake_run(root, name, epochs, done, maps):
    d = root / name
    d.mkdir(parents=True)
    (d / "log.csv").write_text("epoch,step,loss,cls,reg,lr,elapsed_s,val_loss\n"
                               + "".join(f"{e},0,{5.0 - e},,,,,\n{e},1,{3.0 - e},,,,,\n" for e in range(done)))
    (d / "val.csv").write_text(VAL + "".join(f"{e},60.0,4.0,0,0.1,0.2,{2 * m},{m},10\n" for e, m in enumerate(maps)))
    (d / "summary.json").write_text(json.dumps({"preset": name[:-3], "epochs_done": done, "epochs": epochs}))
    top = max(range(done), key=lambda e: maps[e])
    (d / "best.json").write_text(json.dumps({"epoch": top, "map": maps[top], "num_pred": 10,
                                             "ap": {"0.5": 0.0, "1.0": 0.1, "2.0": 0.2, "4.0": 2 * maps[top]}}))
    return d


def test_a_record_keeps_curves_best_epoch_and_schedule(tmp_path):
    run = fake_run(tmp_path / "live", "kpbev-ms-s0", 3, 3, [0.1, 0.3, 0.2])
    rec = record.write(run, tmp_path / "records")
    assert sorted(p.name for p in rec.iterdir()) == ["best.json", "loss.csv", "summary.json", "val.csv"]
    assert record.epoch_losses(rec) == record.epoch_losses(run) == {0: 4.0, 1: 3.0, 2: 2.0}
    assert plot_runs.read_run(rec) == plot_runs.read_run(run)
    assert compare_runs.finished_runs([tmp_path / "records"], 3)["kpbev-ms"][0]["map"] == 0.3
    with pytest.raises(ValueError):
        record.write(tmp_path / "live", tmp_path / "records")
    (run / "val.csv").unlink()
    with pytest.raises(FileNotFoundError):
        record.write(run, tmp_path / "records")


def test_the_first_root_holding_a_run_wins(tmp_path):
    fake_run(tmp_path / "records", "kpbev-ss-s0", 3, 3, [0.1, 0.2, 0.3])
    fake_run(tmp_path / "records", "kpbev-ss-s1", 3, 3, [0.1, 0.2, 0.4])
    live = fake_run(tmp_path / "live", "kpbev-ss-s1", 3, 2, [0.1, 0.5])
    (tmp_path / "live" / "notes").mkdir()
    dirs = record.run_dirs([tmp_path / "live", tmp_path / "records", tmp_path / "absent"])
    assert dirs == {"kpbev-ss": {0: tmp_path / "records" / "kpbev-ss-s0", 1: live}}
    # The live seed 1 is unfinished: it does not hide the finished record of seed 1.
    runs = compare_runs.finished_runs([tmp_path / "live", tmp_path / "records"], 3)["kpbev-ss"]
    assert list(runs) == [0, 1] and runs[1]["map"] == 0.4


def test_a_finished_record_is_not_replaced_by_an_unfinished_or_other_schedule_run(tmp_path):
    rec = record.write(fake_run(tmp_path / "a", "kpbev-ss-s0", 3, 3, [0.1, 0.2, 0.3]), tmp_path / "records")
    with pytest.raises(FileExistsError):
        record.write(fake_run(tmp_path / "b", "kpbev-ss-s0", 3, 2, [0.1, 0.5]), tmp_path / "records")
    with pytest.raises(FileExistsError):
        record.write(fake_run(tmp_path / "c", "kpbev-ss-s0", 2, 2, [0.1, 0.6]), tmp_path / "records")
    assert json.loads((rec / "best.json").read_text())["map"] == 0.3
    # A finished run of the same schedule replaces it (a rerun), and --force replaces anything.
    record.write(fake_run(tmp_path / "d", "kpbev-ss-s0", 3, 3, [0.1, 0.2, 0.4]), tmp_path / "records")
    assert json.loads((rec / "best.json").read_text())["map"] == 0.4
    record.main([str(tmp_path / "c" / "kpbev-ss-s0"), "--records", str(tmp_path / "records"), "--force"])
    assert json.loads((rec / "best.json").read_text())["map"] == 0.6


def test_plots_draw_curves_and_points_of_records_without_curves(tmp_path):
    fake_run(tmp_path / "records", "kppillars-ss-s0", 3, 3, [0.1, 0.3, 0.2])
    lost = tmp_path / "records" / "kpbev-ss-s0"
    lost.mkdir()
    (lost / "summary.json").write_text(json.dumps({"epochs_done": 60, "epochs": 60, "source": "card"}))
    (lost / "best.json").write_text(json.dumps({"epoch": 55, "map": 0.34, "ap": {}, "source": "card"}))
    out = tmp_path / "plots"
    plot_runs.main(["--runs", str(tmp_path / "records"), "--out", str(out)])
    assert sorted(p.name for p in out.iterdir()) == ["kppillars-ss.png", "summary.png"]


def test_ship_measures_the_file_again_and_refuses_a_mismatch(kpbev_bin, astyx_root, repo, tmp_path):
    """The shipped pointpillars-ss file stands in for a run's best epoch, measured on 4 frames."""
    from kpbev_train.evaluate import core_ap

    run = tmp_path / "runs" / "pointpillars-ss-s0"
    run.mkdir(parents=True)
    shutil.copyfile(repo / "models" / "astyx-pointpillars-ss.safetensors", run / "best.safetensors")
    car = core_ap(run / "best.safetensors", astyx_root, "320..324", tmp_path / "eval", kpbev_bin)
    assert car["map"] > 0
    (run / "log.csv").write_text("epoch,step,loss,cls,reg,lr,elapsed_s,val_loss\n0,0,2.0,,,,,\n")
    (run / "val.csv").write_text(VAL + f"0,60.0,1.0,0,0,0,{car['ap']['4.0']},{car['map']},{car['num_pred']}\n")
    (run / "summary.json").write_text(json.dumps({"preset": "pointpillars-ss", "epochs_done": 1, "epochs": 1}))
    best = {"epoch": 0, "map": car["map"], "ap": car["ap"], "num_pred": car["num_pred"]}
    models = tmp_path / "models"
    models.mkdir()
    args = [str(run), "--astyx", str(astyx_root), "--frames", "320..324", "--kpbev", str(kpbev_bin),
            "--models", str(models)]

    (run / "best.json").write_text(json.dumps({**best, "map": car["map"] + 1e-3}))
    with pytest.raises(ValueError):
        ship.main(args)
    assert list(models.iterdir()) == []

    (run / "best.json").write_text(json.dumps(best))
    ship.main(args)
    shipped = models / "astyx-pointpillars-ss.safetensors"
    assert shipped.read_bytes() == (run / "best.safetensors").read_bytes()
    assert json.loads((models / "runs" / run.name / "best.json").read_text()) == best
    assert (models / "plots" / "pointpillars-ss.png").exists()
