//! The View-of-Delft radar reader on the three example frames of ../shared/datasets.

use kpbev_core::Pose;

use crate::common::dataset;

#[test]
fn reads_the_example_frames_and_detects_on_them() {
    let Some(root) = dataset("view-of-delft-example") else { return };
    for (id, n) in [(549u32, 322usize), (1047, 352), (1201, 242)] {
        let pts = kpbev::vod::read_points(&root, id).unwrap();
        assert_eq!(pts.len(), n, "frame {id}");
        assert!(pts
            .iter()
            .all(|p| [p.x, p.y, p.z, p.rcs, p.v_r, p.v_r_compensated, p.time].iter().all(|v| v.is_finite())));
        // Radar in front of the car: forward x, some range.
        assert!(pts.iter().map(|p| p.x).fold(0.0, f32::max) > 10.0);
        let radar: Vec<_> = pts.iter().map(|p| p.radar_point()).collect();
        let (_, model) = &crate::common::reduced_models()[1];
        let caps = crate::common::caps(1);
        let mut det = crate::common::detector(model, &caps);
        det.push_sweep(0, 0, &Pose::IDENTITY, &Pose::IDENTITY, &radar).unwrap();
        let mut out = crate::common::out_buf(&caps);
        assert!(det.detect(0, &Pose::IDENTITY, &mut out).unwrap() > 0);
    }
    assert!(kpbev::vod::parse(&[0u8; 27]).is_err());
}
