"""The package's API: detector lifecycle, errors, poses, stats, readers and the metric."""

import json
import math
import subprocess
import threading
import time

import numpy as np
import pytest

import kpbev


def cloud(n=300, seed=0):
    """Random points in front of the radar (sensor frame), float32 [n, 4]."""
    rng = np.random.default_rng(seed)
    pts = np.empty((n, 4), np.float32)
    pts[:, 0] = rng.uniform(2, 80, n)
    pts[:, 1] = rng.uniform(-30, 30, n)
    pts[:, 2] = rng.normal(0, 3, n)
    pts[:, 3] = rng.uniform(30, 70, n)
    return pts


def yaw_pose(t, yaw):
    return (t, [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def yaw_matrix(t, yaw):
    m = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = t
    return m


def test_module_surface():
    assert kpbev.__version__ == "0.1.0"
    assert kpbev.DETECTION_DTYPE.names == ("x", "y", "yaw", "length", "width", "score", "class")
    assert kpbev.DETECTION_DTYPE.itemsize == 28  # the C API's kpbev_detection
    for name, status in [
        ("InvalidModelError", 2),
        ("UnsupportedModelError", 3),
        ("ArenaTooSmallError", 4),
        ("CapacityExceededError", 5),
        ("InvalidInputError", 6),
        ("UnknownSensorError", 7),
        ("OutOfOrderError", 8),
        ("OutputTooSmallError", 9),
        ("BackendUnavailableError", 10),
        ("InternalError", 12),
    ]:
        cls = getattr(kpbev, name)
        assert issubclass(cls, kpbev.Error) and issubclass(kpbev.Error, Exception)
        assert cls.status == status


def test_detect_basics(small_model):
    det = kpbev.Detector(small_model, max_sensors=2, sweeps_per_sensor=3, max_points_per_sweep=500, max_detections=50)
    assert det.class_names == ["car"]
    assert det.capacities == {"max_sensors": 2, "sweeps_per_sensor": 3, "max_points_per_sweep": 500, "max_detections": 50}
    assert det.precision == "f32"
    assert det.config["preset"] == "kpbev-ms"
    assert det.arena_bytes == kpbev.arena_bytes(small_model, 2, 3, 500, 50)
    assert "kpbev-ms" in repr(det)

    empty = det.detect(0, None)
    assert empty.dtype == kpbev.DETECTION_DTYPE and len(empty) == 0

    det.push_sweep(0, 1_000, None, None, cloud())
    det.push_sweep(1, 2_000, yaw_pose([1.0, 0.5, 0.3], 0.2), None, cloud(200, 1))
    out = det.detect(2_000, None)
    assert out.dtype == kpbev.DETECTION_DTYPE
    assert 0 < len(out) <= 50  # random weights find "cars" everywhere
    assert np.all(np.diff(out["score"]) <= 0)  # best first
    assert np.all(out["class"] == 0)
    assert np.all(np.abs(out["yaw"]) <= np.float32(math.pi))
    out["score"] = 0  # the array is the caller's (writable, owns its memory)

    s = det.stats()
    assert s["arena_bytes"] == det.arena_bytes
    assert (s["sweeps_held"], s["points_held"]) == (2, 500)
    assert s["sweeps_used"] == 2 and s["points_in"] == 500
    assert s["points_used"] + s["points_dropped_outside_grid"] + s["points_dropped_nonfinite"] == 500
    assert s["detections"] == len(out)
    assert len(s["anchors"]) == 4 and s["anchors"][0] > 0
    t = s["times_ns"]
    assert t["total"] > 0 and t["backbone"] > 0 and t["total"] >= t["backbone"]

    # The same frame again gives the same bits; reset forgets every sweep.
    again = det.detect(2_000, None)
    again["score"] = 0
    assert again.tobytes() == out.tobytes()
    det.reset()
    assert det.detect(2_000, None).size == 0
    s = det.stats()
    assert (s["sweeps_held"], s["points_held"], s["points_in"], s["detections"]) == (0, 0, 0, 0)


def test_ring_keeps_the_newest_sweeps(small_model):
    det = kpbev.Detector(small_model, sweeps_per_sensor=2, max_points_per_sweep=100)
    for i in range(4):
        det.push_sweep(0, 1000 * i, None, None, cloud(10 + i, i))
    assert (det.stats()["sweeps_held"], det.stats()["points_held"]) == (2, 12 + 13)
    det.detect(3000, None)
    assert det.stats()["points_in"] == 25


def test_errors_carry_the_core_messages(small_model):
    with pytest.raises(kpbev.InvalidModelError, match=r"^invalid model: Truncated at 'header'$"):
        kpbev.Detector(b"\x00\x01")
    with pytest.raises(kpbev.InvalidModelError):
        kpbev.arena_bytes(b"not a model at all, not at all")
    broken = bytearray(small_model)
    broken[10:20] = b"##########"
    with pytest.raises(kpbev.Error):
        kpbev.Detector(bytes(broken))
    with pytest.raises(kpbev.CapacityExceededError, match="Detections allows 500, 501 requested"):
        kpbev.Detector(small_model, max_detections=501)
    with pytest.raises(kpbev.CapacityExceededError, match="Sensors"):
        kpbev.arena_bytes(small_model, max_sensors=0)

    det = kpbev.Detector(small_model, max_sensors=2, max_points_per_sweep=100)
    with pytest.raises(kpbev.UnknownSensorError, match=r"^unknown sensor 2 \(max_sensors = 2\)$"):
        det.push_sweep(2, 0, None, None, cloud(5))
    with pytest.raises(kpbev.CapacityExceededError, match=r"^capacity exceeded: PointsPerSweep allows 100, 101 requested$"):
        det.push_sweep(0, 0, None, None, cloud(101))
    det.push_sweep(0, 100, None, None, cloud(100))
    with pytest.raises(kpbev.OutOfOrderError, match=r"older than its newest \(100 us\)"):
        det.push_sweep(0, 99, None, None, cloud(5))
    with pytest.raises(kpbev.InvalidInputError, match=r"^invalid input: SensorPose$"):
        det.push_sweep(1, 0, ([0, 0, 0], [0.9, 0, 0, 0]), None, cloud(5))
    with pytest.raises(kpbev.InvalidInputError, match=r"^invalid input: EgoPose$"):
        det.push_sweep(1, 0, None, ([0, 0, math.nan], [1, 0, 0, 0]), cloud(5))
    with pytest.raises(kpbev.InvalidInputError, match="EgoPose"):
        det.detect(100, np.diag([1.0, 1.0, 2.0, 1.0]))  # not a rotation
    with pytest.raises(kpbev.InvalidInputError, match="SensorPose"):
        det.push_sweep(1, 0, np.diag([1.0, -1.0, 1.0, 1.0]), None, cloud(5))  # a reflection
    # Python-side argument errors are ValueError / TypeError, not core errors.
    with pytest.raises(ValueError, match=r"shape \[N, 4\]"):
        det.push_sweep(1, 0, None, None, np.zeros((3, 3), np.float32))
    with pytest.raises(ValueError, match="3 numbers"):
        det.push_sweep(1, 0, ([0, 0], [1, 0, 0, 0]), None, cloud(5))
    with pytest.raises(ValueError, match="4x4 or 3x4"):
        det.detect(0, np.eye(3))
    with pytest.raises(OverflowError):
        det.push_sweep(-1, 0, None, None, cloud(5))
    # Rejected calls changed nothing: one sweep of 100 points is stored.
    assert (det.stats()["sweeps_held"], det.stats()["points_held"]) == (1, 100)
    det.detect(100, None)
    assert det.stats()["points_in"] == 100


def test_pose_forms_agree(small_model):
    """(translation, rotation), a mapping, and a 4x4 matrix name the same transform."""
    pts = cloud(400, 3)
    t, yaw = [1.5, -0.5, 0.2], 0.3
    forms = [
        yaw_pose(t, yaw),
        {"translation": t, "rotation": yaw_pose(t, yaw)[1]},
        yaw_matrix(t, yaw),
        yaw_matrix(t, yaw)[:3],
    ]
    outs = []
    for f in forms:
        det = kpbev.Detector(small_model, max_points_per_sweep=400)
        det.push_sweep(0, 0, f, None, pts)
        outs.append(det.detect(0, None))
    assert outs[0].tobytes() == outs[1].tobytes()  # the same numbers reach the core
    for o in outs[2:]:  # via a quaternion recovered from the matrix: equal to rounding
        assert len(o) == len(outs[0])
        for k in ("x", "y", "yaw", "length", "width", "score"):
            np.testing.assert_allclose(o[k], outs[0][k], rtol=0, atol=1e-3)


def test_points_dtype_conversion_and_nonfinite(small_model):
    det = kpbev.Detector(small_model, max_points_per_sweep=1000)
    pts = cloud(300, 4)
    det.push_sweep(0, 0, None, None, pts)
    a = det.detect(0, None)
    det.reset()
    det.push_sweep(0, 0, None, None, pts.astype(np.float64).tolist())  # a list of lists
    assert det.detect(0, None).tobytes() == a.tobytes()
    det.reset()
    det.push_sweep(0, 0, None, None, np.asfortranarray(pts))  # not C-contiguous
    assert det.detect(0, None).tobytes() == a.tobytes()
    det.reset()
    bad = np.vstack([pts, [[np.nan, 1, 0, 40], [10, np.inf, 0, 40]]]).astype(np.float32)
    det.push_sweep(0, 0, None, None, bad)
    assert det.detect(0, None).tobytes() == a.tobytes()
    assert det.stats()["points_dropped_nonfinite"] == 2
    det.push_sweep(0, 1, None, None, np.zeros((0, 4), np.float32))  # an empty sweep is fine


def test_detect_releases_the_gil(shipped_model):
    """Another Python thread keeps running bytecode while detect runs (paper-size model)."""
    det = kpbev.Detector(shipped_model, max_points_per_sweep=2000)
    det.push_sweep(0, 0, None, None, cloud(1500, 5))
    count = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    th = threading.Thread(target=spin)
    th.start()
    time.sleep(0.05)
    before = count[0]
    t0 = time.perf_counter()
    det.detect(0, None)
    took = time.perf_counter() - t0
    during = count[0] - before
    stop.set()
    th.join()
    assert took > 0.01, took
    # With the GIL held the spinner could not run at all during detect.
    assert during > 1000, (during, took)


def test_threads_share_one_detector(small_model):
    det = kpbev.Detector(small_model, max_points_per_sweep=500)
    det.push_sweep(0, 0, None, None, cloud(300, 6))
    ref = det.detect(0, None).tobytes()
    results = []

    def work():
        for _ in range(3):
            results.append(det.detect(0, None).tobytes())

    threads = [threading.Thread(target=work) for _ in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert results == [ref] * 9


def test_random_model_is_the_clis(small_model, kpbev_bin, tmp_path):
    out = tmp_path / "m.safetensors"
    subprocess.run(
        [kpbev_bin, "model", "new", "--preset", "kpbev-ms", "--grid", "astyx", "--seed", "7", "--compact", "--out", out],
        check=True,
        capture_output=True,
    )
    assert out.read_bytes() == small_model
    with pytest.raises(ValueError, match="unknown preset"):
        kpbev.random_model("nope")


def test_arena_bytes_is_what_model_info_reports(shipped_model, repo_root, kpbev_bin):
    model = repo_root / "models" / "astyx-kpbev-ms.safetensors"
    for sensors, sweeps, points in [(5, 5, 200), (1, 1, 16384), (2, 3, 77)]:
        text = subprocess.run(
            [kpbev_bin, "model", "info", model, "--sensors", str(sensors), "--sweeps", str(sweeps), "--points", str(points)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        line = [ln for ln in text.splitlines() if ln.startswith("arena bytes for")][-1]
        assert f"{sensors} sensors x {sweeps} sweeps x {points} points, 500 detections" in line
        want = int(line.rsplit(":", 1)[1])
        assert kpbev.arena_bytes(shipped_model, sensors, sweeps, points, 500) == want
        assert kpbev.Detector(shipped_model, sensors, sweeps, points, 500).arena_bytes == want


def test_read_astyx(astyx_root):
    pts, objs = kpbev.read_astyx(astyx_root, 320)
    assert pts.dtype == np.float32 and pts.ndim == 2 and pts.shape[1] == 4 and len(pts) > 300
    # The file's first point, columns X Y V_r Mag (Z dropped).
    lines = [ln for ln in (astyx_root / "radar_6455" / "000320.txt").read_text().splitlines() if ln.strip()]
    x, y, _z, v_r, mag = (np.float32(v) for v in lines[1].split())
    assert pts[0].tolist() == [x, y, v_r, mag]
    assert objs.dtype.names == ("class", "x", "y", "z", "length", "width", "height", "yaw", "qw", "qx", "qy", "qz")
    labels = json.loads((astyx_root / "groundtruth_obj3d" / "000320.json").read_text())["objects"]
    assert len(objs) == len(labels)
    assert objs["class"].tolist() == [o["classname"] for o in labels]
    assert objs[0]["x"] == labels[0]["center3d"][0] and objs[0]["length"] == labels[0]["dimension3d"][0]
    with pytest.raises(FileNotFoundError):
        kpbev.read_astyx(astyx_root, 999_999)


def test_read_nuscenes_pcd(nuscenes_pcds):
    f = nuscenes_pcds[0]
    raw = kpbev.read_nuscenes_pcd(f, filters=False, raw=True)
    assert raw.dtype.names[:6] == ("x", "y", "z", "dyn_prop", "id", "rcs") and len(raw) >= 50
    kept = (raw["invalid_state"] == 0) & (raw["dyn_prop"] >= 0) & (raw["dyn_prop"] <= 6) & (raw["ambig_state"] == 3)
    pts = kpbev.read_nuscenes_pcd(f)
    assert pts.dtype == np.float32 and pts.shape == (int(kept.sum()), 4)
    r = raw[kept]
    np.testing.assert_array_equal(pts[:, 0], r["x"])
    np.testing.assert_array_equal(pts[:, 3], r["rcs"])
    v_r = (r["x"] * r["vx_comp"] + r["y"] * r["vy_comp"]) / np.sqrt(r["x"] ** 2 + r["y"] ** 2)
    np.testing.assert_allclose(pts[:, 2], v_r, rtol=1e-5, atol=1e-6)
    assert len(kpbev.read_nuscenes_pcd(f, filters=False)) == len(raw)
    with pytest.raises(FileNotFoundError):
        kpbev.read_nuscenes_pcd(f.parent / "missing.pcd")


def box(token, x, y, name="car", score=-1.0):
    return {
        "sample_token": token,
        "translation": [x, y, 0.8],
        "size": [1.8, 4.5, 1.6],
        "rotation": [1.0, 0.0, 0.0, 0.0],
        "velocity": [0.0, 0.0],
        "detection_name": name,
        "detection_score": score,
        "attribute_name": "",
        "ego_translation": [x, y, 0.8],
        "num_pts": 5,
    }


def test_evaluate_small_sets():
    gt = {"results": {"a": [box("a", 10, 0), box("a", 20, 5)], "b": [box("b", 15, -3)]}}
    pred = {
        "meta": {"use_radar": True},
        "results": {"a": [box("a", 10.2, 0, score=0.9), box("a", 30, 0, score=0.8)], "b": [box("b", 15, -3.5, score=0.7)]},
    }
    r = kpbev.evaluate(gt, pred)
    car = r["classes"]["car"]
    assert (car["num_gt"], car["num_pred"]) == (3, 3)
    assert car["ap"]["4.0"] > car["ap"]["0.5"] >= 0
    assert kpbev.evaluate(json.dumps(gt), json.dumps(pred)) == r
    perfect = {"results": {t: [dict(b, detection_score=0.5) for b in bs] for t, bs in gt["results"].items()}}
    p = kpbev.evaluate(gt, perfect)
    assert all(math.isclose(v, 1.0) for v in p["classes"]["car"]["ap"].values())
    with pytest.raises(ValueError, match="pred"):
        kpbev.evaluate(gt, {"results": {"a": [box("a", 1, 1, name="spaceship", score=0.5)]}})
    with pytest.raises(ValueError, match="gt"):
        kpbev.evaluate("{not json", pred)
    with pytest.raises(TypeError):
        kpbev.evaluate(3, pred)


def test_results_boxes():
    dets = np.zeros(2, kpbev.DETECTION_DTYPE)
    dets[0] = (10.0, 2.0, 0.5, 4.5, 1.8, 0.9, 0)
    dets[1] = (20.0, -3.0, -1.0, 4.0, 1.7, 0.4, 0)
    boxes = kpbev.results_boxes("000001", dets, ["car"])
    assert [b["sample_token"] for b in boxes] == ["000001"] * 2
    b = boxes[0]
    assert b["translation"][:2] == [10.0, 2.0] and b["size"][:2] == [np.float32(1.8), np.float32(4.5)]
    assert b["detection_name"] == "car" and b["detection_score"] == np.float32(0.9)
    assert math.isclose(2 * math.atan2(b["rotation"][3], b["rotation"][0]), 0.5, abs_tol=1e-7)
    moved = kpbev.results_boxes("000001", dets, ["car"], ego_to_world=yaw_pose([100.0, 0.0, 0.0], math.pi / 2))
    assert np.allclose(moved[0]["translation"][:2], [98.0, 10.0])
    with pytest.raises(ValueError, match="class id 0"):
        kpbev.results_boxes("x", dets, [])


def test_astyx_scoring_matches_the_cli(shipped_model, repo_root, astyx_root, kpbev_bin, tmp_path):
    """A notebook's loop (read, detect, results_boxes, evaluate) gives the report of
    `kpbev detect --out` + `kpbev eval --astyx`."""
    frames = range(320, 325)
    det = kpbev.Detector(shipped_model)
    pred = {"meta": {"use_radar": True}, "results": {}}
    for f in frames:
        pts, _ = kpbev.read_astyx(astyx_root, f)
        det.reset()
        det.push_sweep(0, 0, None, None, pts)
        pred["results"][f"{f:06d}"] = kpbev.results_boxes(f"{f:06d}", det.detect(0, None), det.class_names)
    gt = kpbev.astyx_ground_truth(astyx_root, list(frames))
    ours = kpbev.evaluate(gt, pred, extent=kpbev.ASTYX_EXTENT)

    model = repo_root / "models" / "astyx-kpbev-ms.safetensors"
    pred_path, report = tmp_path / "pred.json", tmp_path / "report.json"
    subprocess.run(
        [kpbev_bin, "detect", "--model", model, "--astyx", astyx_root, "--frames", "320..325", "--out", pred_path],
        check=True,
        capture_output=True,
    )
    subprocess.run(
        [kpbev_bin, "eval", "--astyx", astyx_root, "--pred", pred_path, "--out", report],
        check=True,
        capture_output=True,
    )
    theirs = json.loads(report.read_text())
    assert ours == theirs
    assert ours["classes"]["car"]["ap"]["4.0"] > 0

