"""`train.py --resume` (the runs span sessions): a run stopped after an epoch's checkpoint and
resumed ends with the parameters, best epoch and val curve of the same run done in one go; a
checkpoint resumes only under its own schedule; a folder with results but no checkpoint is
refused; a summary that lags its checkpoint catches up."""

import json

import pytest
import torch

from kpbev_train import record, train


class Stop(Exception):
    """Stands for the kill of `notes/stop-after-ckpt.sh`: right after an epoch's summary."""


def args(astyx_root, out, epochs=2, *extra):
    return ["--preset", "pointpillars-ss", "--compact", "--reduced", "--epochs", str(epochs), "--batch", "2",
            "--max-steps", "2", "--threads", "1", "--train-frames", "0..4", "--val-frames", "320..322",
            "--val-limit", "1", "--lr", "1e-3", "--val-ap", "--astyx", str(astyx_root), "--out", str(out),
            "--resume", *extra]


def state(out):
    return torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=False)


def stop_after_first_summary(monkeypatch):
    real = train.write_atomic

    def write(path, text):
        real(path, text)
        if path.name == "summary.json":
            raise Stop

    monkeypatch.setattr(train, "write_atomic", write)


@pytest.fixture
def runs(astyx_root, kpbev_bin, tmp_path, monkeypatch):
    """`(one_go, resumed)`: the same 2-epoch run done in one go and stopped after epoch 0, then
    resumed."""
    monkeypatch.setenv("KPBEV_CLI", str(kpbev_bin))
    one_go, resumed = tmp_path / "one-go", tmp_path / "resumed"
    train.main(args(astyx_root, one_go))
    with monkeypatch.context() as m:
        stop_after_first_summary(m)
        with pytest.raises(Stop):
            train.main(args(astyx_root, resumed))
    assert json.loads((resumed / "summary.json").read_text())["epochs_done"] == 1
    train.main(args(astyx_root, resumed))
    return one_go, resumed


def test_a_resumed_run_ends_as_the_run_done_in_one_go(runs):
    one_go, resumed = runs
    a, b = state(one_go), state(resumed)
    assert a["epoch"] == b["epoch"] == 1
    assert a["model"].keys() == b["model"].keys()
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"]), "parameters differ"
    assert a["sched"]["last_epoch"] == b["sched"]["last_epoch"] == 4
    assert json.loads((one_go / "best.json").read_text()) == json.loads((resumed / "best.json").read_text())
    curve = [{k: v for k, v in r.items() if k != "epoch_s"} for r in record.val_curve(one_go)]
    assert curve == [{k: v for k, v in r.items() if k != "epoch_s"} for r in record.val_curve(resumed)]
    assert [r["epoch"] for r in curve] == [0, 1]
    assert record.epoch_losses(one_go) == record.epoch_losses(resumed)
    assert json.loads((resumed / "summary.json").read_text())["epochs_done"] == 2


def test_a_checkpoint_resumes_only_under_its_own_schedule(runs, astyx_root):
    _, out = runs
    for extra in (["--epochs", "3"], ["--lr", "2e-3"], ["--batch", "1"]):
        with pytest.raises(SystemExit, match="cannot resume"):
            train.main(args(astyx_root, out) + extra)
    # A checkpoint from before the schedule was stored: the scheduler's length decides.
    ck = state(out)
    del ck["schedule"], ck["summary"]
    torch.save(ck, out / "checkpoint.pt")
    with pytest.raises(SystemExit, match="total_steps"):
        train.main(args(astyx_root, out, 3))
    train.main(args(astyx_root, out, 2))  # its own length: nothing left to train


def test_a_lagging_summary_catches_up_with_its_checkpoint(runs, astyx_root):
    _, out = runs
    lagging = json.loads((out / "summary.json").read_text()) | {"epochs_done": 1}
    (out / "summary.json").write_text(json.dumps(lagging))
    train.main(args(astyx_root, out))  # every epoch done: it trains nothing
    assert json.loads((out / "summary.json").read_text())["epochs_done"] == 2


def test_results_without_a_checkpoint_are_not_resumed(runs, astyx_root):
    _, out = runs
    (out / "checkpoint.pt").unlink()
    with pytest.raises(SystemExit, match="no checkpoint"):
        train.main(args(astyx_root, out))


def test_val_ap_ships_the_measured_f32_file_only(astyx_root, tmp_path):
    with pytest.raises(SystemExit, match="F32 only"):
        train.main(args(astyx_root, tmp_path / "run", 2, "--export-dtype", "F16"))
