//! The wgpu backend (kpbev-gpu) against the CPU core, for every preset on a real Astyx frame:
//! head maps within 1e-4 · max(1, |ref|) (f32) and 1e-2 · max(1, |ref|) (f16), the same boxes
//! (≥ 20 a frame) within 1e-3 m, two GPU runs bit-identical. Without an adapter the GPU
//! tests print why they skip; with `KPBEV_EXPECT_GPU=1` (CI, on lavapipe) they fail instead.
//! The plan itself is also checked without a GPU, by running it on the CPU's reference conv.

use crate::common::*;
use kpbev::model_file::Dtype;
use kpbev_core::internal::nn::conv::{Call, ConvKernel, ConvShape, Reference};
use kpbev_core::internal::nn::upsample::upsample2;
use kpbev_core::plan::Slot;
use kpbev_core::ModelFile;
use kpbev_core::{Detection, Detector, Pose, Preset};
use kpbev_gpu::plan::{plan, Buf, Op};
use kpbev_gpu::{GpuError, GpuPrecision, WgpuBackbone};

/// The GPU backend of `model`, or None with the reason printed (a failure when one is expected).
fn gpu(model: &[u8]) -> Option<WgpuBackbone> {
    match WgpuBackbone::new(model) {
        Ok(g) => Some(g),
        Err(e @ (GpuError::NoAdapter { .. } | GpuError::Device(_))) => {
            if std::env::var("KPBEV_EXPECT_GPU").as_deref() == Ok("1") {
                panic!("KPBEV_EXPECT_GPU=1 but the GPU backend is unavailable: {e}");
            }
            eprintln!("skipping: no usable GPU adapter ({e}); install mesa-vulkan-drivers for lavapipe");
            None
        }
        Err(e) => panic!("GPU backend rejected the model: {e}"),
    }
}

/// A detector in the caller's arena (so a backend borrowed by it may be dropped afterwards).
fn local<'a>(model: &[u8], caps: &kpbev_core::Capacities, arena: &'a mut Vec<u8>) -> Detector<'a> {
    arena.resize(kpbev_core::arena_bytes(model, caps).expect("arena_bytes"), 0);
    Detector::new(model, caps, arena).expect("Detector::new")
}

fn run(det: &mut Detector<'_>, pts: &[kpbev_core::RadarPoint], out: &mut [Detection]) -> (Vec<f32>, Vec<f32>, usize) {
    det.reset().expect("reset");
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, pts).expect("push");
    let n = det.detect(0, &Pose::IDENTITY, out).expect("detect");
    let (c, r) = det.head_maps().expect("head maps");
    (c.to_vec(), r.to_vec(), n)
}

fn worst(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    got.iter().zip(want).map(|(g, w)| (g - w).abs() / w.abs().max(1.0)).fold(0.0, f32::max)
}

/// Every reference box has a GPU box of its class within 1e-3 m and 1e-4 in score, one to one.
fn same_boxes(what: &str, got: &[Detection], want: &[Detection]) {
    assert_eq!(got.len(), want.len(), "{what}: {} GPU boxes, {} CPU boxes", got.len(), want.len());
    let mut used = vec![false; got.len()];
    for w in want {
        let hit = got.iter().enumerate().position(|(i, g)| {
            !used[i]
                && g.class_id == w.class_id
                && ((g.x - w.x) as f64).hypot((g.y - w.y) as f64) <= 1e-3
                && (g.score - w.score).abs() <= 1e-4
        });
        match hit {
            Some(i) => used[i] = true,
            None => panic!("{what}: CPU box {w:?} has no GPU box within 1e-3 m"),
        }
    }
}

fn compare(dtype: Dtype, bound: f32) {
    let Some(frames) = astyx_frames(200..201) else { return };
    let pts = &frames[0];
    let caps = caps(1);
    for p in Preset::ALL {
        let m = model(&reduced_config(p), 1, dtype);
        let Some(mut g) = gpu(&m) else { return };
        let mut cpu = detector(&m, &caps);
        let mut arena = Vec::new();
        let mut dev = local(&m, &caps, &mut arena);
        dev.set_backbone(&mut g);
        let (mut oc, mut og) = (out_buf(&caps), out_buf(&caps));
        let (cc, rc, nc) = run(&mut cpu, pts, &mut oc);
        let (cg, rg, ng) = run(&mut dev, pts, &mut og);
        let (wc, wr) = (worst(&cg, &cc), worst(&rg, &rc));
        eprintln!("{} {dtype:?}: cls {wc:.2e}, reg {wr:.2e}, {nc} boxes", p.name());
        assert!(nc >= 20, "{}: only {nc} boxes on the test frame", p.name());
        assert!(wc <= bound && wr <= bound, "{}: head maps off by {wc:e} / {wr:e} (bound {bound:e})", p.name());
        same_boxes(p.name(), &og[..ng], &oc[..nc]);
        let (cg2, rg2, ng2) = run(&mut dev, pts, &mut og);
        assert_eq!(ng2, ng);
        assert!(cg2.iter().zip(&cg).all(|(a, b)| a.to_bits() == b.to_bits()), "{}: cls differs run to run", p.name());
        assert!(rg2.iter().zip(&rg).all(|(a, b)| a.to_bits() == b.to_bits()), "{}: reg differs run to run", p.name());
    }
}

#[test]
fn gpu_matches_cpu_f32() {
    compare(Dtype::F32, 1e-4);
}

#[test]
fn gpu_matches_cpu_f16() {
    // The CPU reference is the core's own f16 path (f16 weights, f32 activations).
    compare(Dtype::F16, 1e-2);
    let m = model(&reduced_config(Preset::PointPillarsSs), 1, Dtype::F16);
    if let Some(g) = gpu(&m) {
        let info = g.adapter_info();
        eprintln!("f16 model on {}: shaders use {:?}", kpbev_gpu::describe(&info), g.precision());
        let has = g.precision() == GpuPrecision::F16;
        let wants = std::env::var("KPBEV_EXPECT_SHADER_F16").as_deref() == Ok("1");
        assert!(has || !wants, "KPBEV_EXPECT_SHADER_F16=1 but the adapter gave no SHADER_F16");
    }
}

/// Without `SHADER_F16` an f16 model runs on widened f32 weights: forced here, it must still
/// match the core's f16 path (the same f16-rounded weights) within the f16 bound.
#[test]
fn f16_model_without_shader_f16_falls_back_to_f32() {
    let Some(frames) = astyx_frames(200..201) else { return };
    let caps = caps(1);
    let m = model(&reduced_config(Preset::KpPillarsBevMs), 1, Dtype::F16);
    if gpu(&m).is_none() {
        return;
    }
    let file = ModelFile::parse(&m).unwrap();
    let adapter = kpbev_gpu::select_adapter().unwrap();
    let mut g = WgpuBackbone::on_adapter_with(&file, adapter, false).unwrap();
    assert_eq!(g.precision(), GpuPrecision::F32);
    let mut cpu = detector(&m, &caps);
    let mut arena = Vec::new();
    let mut dev = local(&m, &caps, &mut arena);
    dev.set_backbone(&mut g);
    let (mut oc, mut og) = (out_buf(&caps), out_buf(&caps));
    let (cc, rc, nc) = run(&mut cpu, &frames[0], &mut oc);
    let (cg, rg, ng) = run(&mut dev, &frames[0], &mut og);
    let (wc, wr) = (worst(&cg, &cc), worst(&rg, &rc));
    eprintln!("f16 model, f32 fallback: cls {wc:.2e}, reg {wr:.2e}, {nc} boxes");
    assert!(wc <= 1e-2 && wr <= 1e-2, "fallback off by {wc:e} / {wr:e}");
    same_boxes("f32 fallback", &og[..ng], &oc[..nc]);
}

#[test]
fn gpu_rejects_another_models_frames_and_keeps_the_detector() {
    let Some(frames) = astyx_frames(200..201) else { return };
    let caps = caps(1);
    let a = model(&reduced_config(Preset::PointPillarsSs), 1, Dtype::F32);
    let b = model(&reduced_config(Preset::KpbevSs), 1, Dtype::F32);
    let Some(mut g) = gpu(&a) else { return };
    let mut arena = Vec::new();
    let mut det = local(&b, &caps, &mut arena);
    det.set_backbone(&mut g);
    let mut out = out_buf(&caps);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let e = det.detect(0, &Pose::IDENTITY, &mut out).unwrap_err();
    assert!(matches!(e, kpbev_core::Error::UnsupportedModel { .. }), "{e:?}");
    // The sweep is kept: back on the CPU, the same call succeeds like a fresh detector's.
    det.clear_backbone();
    let n = det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
    let mut fresh = detector(&b, &caps);
    let mut o2 = out_buf(&caps);
    let (_, _, n2) = run(&mut fresh, &frames[0], &mut o2);
    assert_eq!(bits(&out[..n]), bits(&o2[..n2]));
}

/// A backbone that hands the GPU backend head-map slices one value short (`short`), or the
/// detector's own.
struct Shortened<'g> {
    g: &'g mut WgpuBackbone,
    short: bool,
}

impl kpbev_core::Backbone for Shortened<'_> {
    fn forward(
        &mut self,
        cfg: &kpbev_core::Config,
        grids: kpbev_core::Grids<'_>,
        cls: &mut [f32],
        reg: &mut [f32],
    ) -> Result<(), kpbev_core::Error> {
        let n = cls.len() - usize::from(self.short);
        self.g.forward(cfg, grids, &mut cls[..n], reg)
    }
}

/// A call against the backend's contract is `Internal` (a bug, not "no GPU": a caller must
/// not fall back to the CPU on it), and the backend stays usable: the next frame with the
/// detector's own slices gives the CPU's boxes.
#[test]
fn contract_breach_is_internal_and_the_backend_recovers() {
    let Some(frames) = astyx_frames(200..201) else { return };
    let caps = caps(1);
    let m = model(&reduced_config(Preset::KpbevSs), 1, Dtype::F32);
    let Some(mut g) = gpu(&m) else { return };
    let mut short = Shortened { g: &mut g, short: true };
    let mut arena = Vec::new();
    let mut det = local(&m, &caps, &mut arena);
    det.set_backbone(&mut short);
    let mut out = out_buf(&caps);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let e = det.detect(0, &Pose::IDENTITY, &mut out).unwrap_err();
    assert!(matches!(e, kpbev_core::Error::Internal { .. }), "{e:?}");
    let mut whole = Shortened { g: &mut g, short: false };
    let mut det = local(&m, &caps, &mut arena);
    det.set_backbone(&mut whole);
    let (_, _, n) = run(&mut det, &frames[0], &mut out);
    let mut cpu = detector(&m, &caps);
    let mut o2 = out_buf(&caps);
    let (_, _, n2) = run(&mut cpu, &frames[0], &mut o2);
    same_boxes("after the breach", &out[..n], &o2[..n2]);
}

/// A GPU backend built from another file with the same config (another seed) is refused by
/// the detector (its weights id), and one built from the detector's file, also in F16
/// (packed as f16 and, without SHADER_F16, widened), is accepted.
#[test]
fn gpu_of_another_seed_is_refused() {
    let Some(frames) = astyx_frames(200..201) else { return };
    let caps = caps(1);
    let cfg = reduced_config(Preset::KpbevSs);
    let (a, b) = (model(&cfg, 1, Dtype::F32), model(&cfg, 2, Dtype::F32));
    let Some(mut g) = gpu(&b) else { return };
    let mut arena = Vec::new();
    let mut det = local(&a, &caps, &mut arena);
    det.set_backbone(&mut g);
    let mut out = out_buf(&caps);
    det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
    let e = det.detect(0, &Pose::IDENTITY, &mut out).unwrap_err();
    assert!(matches!(e, kpbev_core::Error::UnsupportedModel { .. }), "{e:?}");
    for file in [a.clone(), model(&cfg, 1, Dtype::F16)] {
        let Some(mut g) = gpu(&file) else { return };
        let mut arena = Vec::new();
        let mut det = local(&file, &caps, &mut arena);
        det.set_backbone(&mut g);
        run(&mut det, &frames[0], &mut out);
    }
}

#[test]
fn unknown_adapter_name_is_backend_unavailable() {
    let e = kpbev_gpu::adapter::find_adapter(wgpu_all(), Some("no adapter is called this")).unwrap_err();
    assert!(matches!(e, GpuError::NoAdapter { .. }), "{e}");
    assert!(matches!(kpbev_core::Error::from(e), kpbev_core::Error::BackendUnavailable));
}

fn wgpu_all() -> kpbev_gpu::adapter::Backends {
    kpbev_gpu::adapter::Backends::all()
}

/// The plan run on the CPU (reference conv, upsampling, copies) gives the CPU detector's head
/// maps: checks buffer wiring, offsets and layer order without any GPU.
#[test]
fn plan_on_the_cpu_equals_the_detector() {
    let Some(frames) = astyx_frames(200..201) else { return };
    let caps = caps(1);
    for p in Preset::ALL {
        let m = model(&reduced_config(p), 2, Dtype::F32);
        let file = ModelFile::parse(&m).unwrap();
        let cfg = *file.config();
        let pl = plan(&cfg).unwrap();
        let sizes = file.weight_sizes().unwrap();
        let (mut w, mut b) = (vec![0f32; sizes.weights], vec![0f32; sizes.biases]);
        file.pack(&mut w, &mut b).unwrap();

        // The grids the detector rendered, captured through a recording backbone.
        let mut rec = Recorder::default();
        let mut out = out_buf(&caps);
        {
            let mut arena = Vec::new();
            let mut det = local(&m, &caps, &mut arena);
            det.set_backbone(&mut rec);
            det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &frames[0]).unwrap();
            det.detect(0, &Pose::IDENTITY, &mut out).unwrap();
        }
        let mut mem: Vec<Vec<f32>> = pl.sizes.iter().map(|&n| vec![0f32; n]).collect();
        for (i, slot) in pl.grids.iter().enumerate() {
            if let Some(s) = slot {
                mem[s.dst.buf.index()][s.dst.off..s.dst.off + s.len].copy_from_slice(&rec.grids[i][..s.len]);
            }
        }
        for op in &pl.ops {
            match *op {
                Op::Conv { layer, src, dst, h, w: width, stride, accumulate, relu, .. } => {
                    let packed = kpbev_core::internal::model::weights::Packed {
                        w: &w[layer.w_off..layer.w_off + layer.c_out * layer.c_in * layer.k * layer.k],
                        bias: &b[layer.b_off..layer.b_off + layer.c_out],
                        kernel_points: &[],
                        c_in: layer.c_in,
                        c_out: layer.c_out,
                    };
                    let x = mem[src.buf.index()][src.off..].to_vec();
                    let shape = ConvShape { h, w: width, k: layer.k, stride };
                    let c = Call::dense(&x[..], shape, accumulate, relu);
                    Reference::conv(c, &packed, &mut mem[dst.buf.index()][dst.off..]);
                }
                Op::Upsample { src, dst, c, h, w: width } => {
                    let x = mem[src.buf.index()][src.off..].to_vec();
                    upsample2(&x, c, h, width, &mut mem[dst.buf.index()][dst.off..]);
                }
                Op::Copy { src, dst, len } => {
                    let x = mem[src.buf.index()][src.off..src.off + len].to_vec();
                    mem[dst.buf.index()][dst.off..dst.off + len].copy_from_slice(&x);
                }
            }
        }
        let mut det = detector(&m, &caps);
        let (cc, rc, _) = run(&mut det, &frames[0], &mut out);
        let cls_at = Buf::Slot(Slot::Cls).index();
        let reg_at = Buf::Slot(Slot::Reg).index();
        let (wc, wr) = (worst(&mem[cls_at][..pl.cls_len], &cc), worst(&mem[reg_at][..pl.reg_len], &rc));
        assert!(wc <= 1e-4 && wr <= 1e-4, "{}: plan on the CPU off by {wc:e} / {wr:e}", p.name());
    }
}

/// A backbone that keeps the grids it is handed (f32 models) and writes nothing.
#[derive(Default)]
struct Recorder {
    grids: Vec<Vec<f32>>,
}

impl kpbev_core::Backbone for Recorder {
    fn forward(
        &mut self,
        _: &kpbev_core::Config,
        grids: kpbev_core::Grids<'_>,
        _: &mut [f32],
        _: &mut [f32],
    ) -> Result<(), kpbev_core::Error> {
        if let kpbev_core::Grids::F32(g) = grids {
            self.grids = g.iter().map(|s| s.to_vec()).collect();
        }
        Ok(())
    }
}
