"""`train/astyx-queue.sh`: a finished run is not trained again, and one stopped before its
record was written gets its record; the runs measure with a copy of the CLI named by its
content."""

import hashlib
import json
import os
import subprocess

from test_records import fake_run


def test_a_finished_run_without_a_record_gets_one_and_is_not_trained_again(repo, kpbev_bin, tmp_path):
    runs, records = tmp_path / "runs", tmp_path / "records"
    run = fake_run(runs, "kpbev-ss-s0", 3, 3, [0.1, 0.3, 0.2])
    env = dict(os.environ, KPBEV_RUNS=str(runs), KPBEV_RECORDS=str(records))
    queue = ["bash", str(repo / "train" / "astyx-queue.sh"), "--epochs", "3", "kpbev-ss:0"]
    # Training for real would take minutes: the timeout fails the test if the run is not skipped.
    r = subprocess.run(queue, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "kpbev-ss seed 0 (3 epochs) is done" in r.stdout
    assert json.loads((records / "kpbev-ss-s0" / "best.json").read_text())["map"] == 0.3
    assert not (run / "checkpoint.pt").exists()
    digest = hashlib.sha256(kpbev_bin.read_bytes()).hexdigest()[:16]
    assert (runs / "bin" / f"kpbev-{digest}").read_bytes() == kpbev_bin.read_bytes()
    # Run again: the record is there and the same, so nothing is written.
    stamp = (records / "kpbev-ss-s0" / "summary.json").stat().st_mtime_ns
    r = subprocess.run(queue, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "record of" not in r.stdout, r.stdout + r.stderr
    assert (records / "kpbev-ss-s0" / "summary.json").stat().st_mtime_ns == stamp
