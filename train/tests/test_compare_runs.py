"""The comparisons of finished runs: only finished runs of the asked schedule count, seed means
and spreads are right, and each comparison says which way and whether the seed ranges overlap."""

import json
import math

from kpbev_train.compare_runs import comparisons, finished_runs, main, summarise


def run(root, name, epochs, done, ap4, m):
    d = root / name
    d.mkdir()
    (d / "summary.json").write_text(json.dumps({"epochs": epochs, "epochs_done": done}))
    (d / "best.json").write_text(json.dumps({"epoch": done - 1, "map": m,
                                             "ap": {"0.5": 0.0, "1.0": 0.0, "2.0": 0.0, "4.0": ap4}}))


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
    assert "Highest mean mAP of the finished presets: pointpillars-ss (0.2600); not finished:" in out
    assert json.loads((tmp_path / "c.json").read_text())["epochs"] == 60
