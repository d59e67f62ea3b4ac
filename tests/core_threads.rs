//! The convs and the point loops (preprocessing, KPBEV rendering) split over two threads
//! (`Detector::set_fork`, `kpbev::threads::TwoThreads`) give the same head maps and boxes, bit
//! for bit, as one thread, for every preset on real frames.

use crate::common::*;
use kpbev_core::Pose;

#[test]
fn two_threads_give_the_same_bits() {
    let Some(frames) = astyx_frames(210..212) else { return };
    let caps = caps(1);
    // The detectors borrow their arenas for the whole test, so the fork lives as long.
    let fork: &'static _ = Box::leak(Box::new(kpbev::threads::TwoThreads::new().unwrap()));
    for (p, m) in reduced_models() {
        let mut one = detector(m, &caps);
        let mut two = detector(m, &caps);
        two.set_fork(fork);
        let (mut o1, mut o2) = (out_buf(&caps), out_buf(&caps));
        for pts in &frames {
            let mut n = [0usize; 2];
            for (k, (d, o)) in [(&mut one, &mut o1), (&mut two, &mut o2)].into_iter().enumerate() {
                d.reset().expect("reset");
                d.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, pts).unwrap();
                n[k] = d.detect(0, &Pose::IDENTITY, o).unwrap();
            }
            assert!(n[0] >= 20, "{}: {} boxes", p.name(), n[0]);
            assert_eq!(bits(&o1[..n[0]]), bits(&o2[..n[1]]), "{}: boxes differ", p.name());
            let h1: Vec<u32> = one.head_maps().map(|(c, r)| c.iter().chain(r).map(|v| v.to_bits()).collect()).unwrap();
            let h2: Vec<u32> = two.head_maps().map(|(c, r)| c.iter().chain(r).map(|v| v.to_bits()).collect()).unwrap();
            assert!(h1 == h2, "{}: head maps differ", p.name());
        }
    }
}

/// The core's stack need (docs/safety.md): every preset detects a real frame, sparse and
/// dense, f32 and f16, on a thread with a 64 KiB stack (an overflow aborts the test binary).
#[test]
fn detect_fits_a_64_kib_stack() {
    let Some(frames) = astyx_frames(210..211) else { return };
    let caps = caps(1);
    let f16 = model(&reduced_config(reduced_models()[7].0), 3, kpbev::model_file::Dtype::F16);
    let models: Vec<&[u8]> = reduced_models().iter().map(|(_, m)| m.as_slice()).chain([f16.as_slice()]).collect();
    for m in models {
        let mut det = detector(m, &caps);
        let pts = &frames[0];
        std::thread::scope(|s| {
            std::thread::Builder::new()
                .stack_size(64 << 10)
                .spawn_scoped(s, || {
                    let mut out = out_buf(&caps);
                    for dense in [false, true] {
                        det.set_dense(dense);
                        det.reset().expect("reset");
                        det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, pts).unwrap();
                        assert!(det.detect(0, &Pose::IDENTITY, &mut out).unwrap() > 0);
                    }
                })
                .unwrap()
                .join()
                .unwrap();
        });
    }
}
