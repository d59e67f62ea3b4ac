"""The same bits three ways: real Astyx frames through (a) this package, (b) the Rust core as
the CLI runs it (`kpbev detect --out`), and (c) the C API (`libkpbev_ffi.so` through ctypes,
with the header's structs). Every float of every box must be equal to the bit.

The CLI writes results boxes (JSON, f64 with round-trip precision): x, y, width, length and
score are the core's f32 values widened to f64, so they come back exactly; the heading is
written as the quaternion [cos(yaw/2), 0, 0, sin(yaw/2)], and 2·atan2(qz, qw) rounded to f32
gives the core's yaw back exactly (the f64 error, ~1e-16, is far below half an f32 ulp). The
only loss would be the sign of a zero x or y (the identity pose's `1·x + 0·y + 0·z + 0`),
which the comparison accepts.
"""

import ctypes
import json
import math
import subprocess

import numpy as np

import kpbev

FRAMES = range(320, 325)
# The capacities `kpbev detect --astyx` uses; Astyx frames are single sweeps at t = 0 with
# identity poses (the radar frame is the ego frame).
CAPS = (1, 1, 16384, 500)


def through_python(model, root):
    det = kpbev.Detector(model, *CAPS)
    out = {}
    for f in FRAMES:
        pts, _ = kpbev.read_astyx(root, f)
        det.reset()
        det.push_sweep(0, 0, None, None, pts)
        out[f] = det.detect(0, None)
    return out, det.class_names


def through_cli(kpbev_bin, model_path, root, tmp_path, class_names):
    pred = tmp_path / "pred.json"
    subprocess.run(
        [kpbev_bin, "detect", "--model", model_path, "--astyx", root, "--frames", f"{FRAMES[0]}..{FRAMES[-1] + 1}", "--out", pred],
        check=True,
        capture_output=True,
    )
    results = json.loads(pred.read_text())["results"]
    out = {}
    for f in FRAMES:
        boxes = results[f"{f:06d}"]
        arr = np.zeros(len(boxes), kpbev.DETECTION_DTYPE)
        for i, b in enumerate(boxes):
            x, y = b["translation"][:2]
            w, l = b["size"][:2]
            for v in (x, y, w, l, b["detection_score"]):
                assert float(np.float32(v)) == v, f"{v!r} is not an f32 value"
            q = b["rotation"]
            assert q[1] == 0 and q[2] == 0
            yaw = 2.0 * math.atan2(q[3], q[0])
            arr[i] = (x, y, np.float32(yaw), l, w, b["detection_score"], class_names.index(b["detection_name"]))
        out[f] = arr
    return out


class Caps(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint32) for n in ("max_sensors", "sweeps_per_sensor", "max_points_per_sweep", "max_detections")]


class Pose(ctypes.Structure):
    _fields_ = [("translation", ctypes.c_double * 3), ("rotation", ctypes.c_double * 4)]


class Detection(ctypes.Structure):
    _fields_ = [(n, ctypes.c_float) for n in ("x", "y", "yaw", "length", "width", "score")] + [("class_id", ctypes.c_uint32)]


def through_c(lib_path, model, root):
    assert ctypes.sizeof(Caps) == 16 and ctypes.sizeof(Pose) == 56 and ctypes.sizeof(Detection) == 28
    lib = ctypes.CDLL(str(lib_path))
    P, sz = ctypes.POINTER, ctypes.c_size_t
    lib.kpbev_arena_size.argtypes = [ctypes.c_char_p, sz, P(Caps), P(sz)]
    lib.kpbev_init.argtypes = [ctypes.c_char_p, sz, P(Caps), ctypes.c_void_p, sz, P(ctypes.c_void_p)]
    lib.kpbev_reset.argtypes = [ctypes.c_void_p]
    lib.kpbev_push_sweep.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint64, P(Pose), P(Pose), ctypes.c_void_p, sz]
    lib.kpbev_detect.argtypes = [ctypes.c_void_p, ctypes.c_uint64, P(Pose), P(Detection), sz, P(sz)]
    lib.kpbev_release.argtypes = [ctypes.c_void_p]
    for fn in ("kpbev_arena_size", "kpbev_init", "kpbev_reset", "kpbev_push_sweep", "kpbev_detect", "kpbev_release"):
        getattr(lib, fn).restype = ctypes.c_int

    caps = Caps(*CAPS)
    need = sz()
    assert lib.kpbev_arena_size(model, len(model), ctypes.byref(caps), ctypes.byref(need)) == 0
    arena = ctypes.create_string_buffer(need.value)
    det = ctypes.c_void_p()
    assert lib.kpbev_init(model, len(model), ctypes.byref(caps), arena, need.value, ctypes.byref(det)) == 0
    identity = Pose((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    boxes = (Detection * CAPS[3])()
    n = sz()
    out = {}
    try:
        for f in FRAMES:
            pts, _ = kpbev.read_astyx(root, f)
            pts = np.ascontiguousarray(pts, np.float32)
            assert lib.kpbev_reset(det) == 0
            assert lib.kpbev_push_sweep(det, 0, 0, ctypes.byref(identity), ctypes.byref(identity), pts.ctypes.data, len(pts)) == 0
            assert lib.kpbev_detect(det, 0, ctypes.byref(identity), boxes, CAPS[3], ctypes.byref(n)) == 0
            out[f] = np.frombuffer(bytes(boxes), kpbev.DETECTION_DTYPE, count=n.value).copy()
    finally:
        lib.kpbev_release(det)
    return out


def assert_same_bits(a, b, what, zero_sign_ok=()):
    assert a.dtype == b.dtype and len(a) == len(b), f"{what}: {len(a)} vs {len(b)} boxes"
    for k in a.dtype.names:
        ua, ub = a[k].view(np.uint32), b[k].view(np.uint32)
        diff = ua != ub
        if k in zero_sign_ok:
            diff &= ~((a[k] == 0) & (b[k] == 0))
        assert not diff.any(), f"{what}: field {k} differs at {np.flatnonzero(diff)[:5]}: {a[k][diff][:5]} vs {b[k][diff][:5]}"


def test_python_rust_and_c_give_the_same_bits(repo_root, astyx_root, kpbev_bin, ffi_lib, tmp_path):
    model_path = repo_root / "models" / "astyx-kpbev-ms.safetensors"
    model = model_path.read_bytes()
    py, names = through_python(model, astyx_root)
    rust = through_cli(kpbev_bin, model_path, astyx_root, tmp_path, names)
    c = through_c(ffi_lib, model, astyx_root)
    total = 0
    for f in FRAMES:
        assert py[f].tobytes() == c[f].tobytes(), f"frame {f}: Python and the C API differ"
        assert_same_bits(py[f], rust[f], f"frame {f}: Python vs the CLI", zero_sign_ok=("x", "y"))
        total += len(py[f])
    assert total > 0  # the shipped model finds boxes on these frames
