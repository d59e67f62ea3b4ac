//! Files of the simulated dataset: radar PCDs in the exact layout of the real nuScenes files
//! (the same ASCII header, 43-byte records, zero padding to 4,096 + 43·N bytes), empty LIDAR_TOP
//! `.pcd.bin` files, the 1×1 map mask PNG the devkit checks for, deterministic tokens, and the
//! fixed tables (category, attribute, visibility) with the real nuScenes names.

use std::path::Path;

use crate::nuscenes::tables::{Attribute, Category, Visibility};
use crate::pcd::{PcdPoint, POINT_BYTES};
use crate::rng::Rng;

/// Header plus zero padding of every real nuScenes radar file: a file holding N points is
/// `4096 + 43·N` bytes (9,471 for the sensor's maximum of 125).
pub const HEADER_BLOCK_BYTES: usize = 4096;

/// The bytes of a radar PCD file holding `points`.
pub fn pcd_bytes(points: &[PcdPoint]) -> Vec<u8> {
    let n = points.len();
    let mut out = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n\
         FIELDS x y z dyn_prop id rcs vx vy vx_comp vy_comp is_quality_valid ambig_state x_rms y_rms invalid_state pdh0 vx_rms vy_rms\n\
         SIZE 4 4 4 1 2 4 4 4 4 4 1 1 1 1 1 1 1 1\n\
         TYPE F F F I I F F F F F I I I I I I I I\n\
         COUNT 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1\n\
         WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    .into_bytes();
    for p in points {
        let start = out.len();
        for v in [p.x, p.y, p.z] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.push(p.dyn_prop as u8);
        out.extend_from_slice(&p.id.to_le_bytes());
        for v in [p.rcs, p.vx, p.vy, p.vx_comp, p.vy_comp] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in [p.is_quality_valid, p.ambig_state, p.x_rms, p.y_rms, p.invalid_state, p.pdh0, p.vx_rms, p.vy_rms] {
            out.push(v as u8);
        }
        debug_assert_eq!(out.len() - start, POINT_BYTES);
    }
    // Zero padding as in the real files (the devkit needs at least one byte after the last
    // record).
    let len = (HEADER_BLOCK_BYTES + n * POINT_BYTES).max(out.len() + 1);
    out.resize(len, 0);
    out
}

/// Writes `bytes` to `root/rel`, creating folders.
pub fn write(root: &Path, rel: &str, bytes: &[u8]) -> Result<(), String> {
    let path = root.join(rel);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(&path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// A 1×1 black greyscale PNG (the map mask; the devkit only opens it when rendering maps).
pub fn map_png() -> Result<Vec<u8>, String> {
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, 1, 1);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| e.to_string())?;
        w.write_image_data(&[0]).map_err(|e| e.to_string())?;
    }
    Ok(buf)
}

/// Deterministic 32-hex-digit tokens.
pub struct Tokens(Rng);

impl Tokens {
    pub fn new(seed: u64) -> Tokens {
        Tokens(Rng::new(seed ^ 0x746F_6B65_6E73))
    }

    /// The next token.
    pub fn next_token(&mut self) -> String {
        format!("{:016x}{:016x}", self.0.next_u64(), self.0.next_u64())
    }
}

/// A fixed token for a name (FNV-1a, spread by the PRNG), so fixed tables keep their tokens
/// across seeds.
pub fn name_token(name: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
    }
    Tokens::new(h).next_token()
}

/// The 23 categories of nuScenes v1.0.
pub fn categories() -> Vec<Category> {
    const C: [(&str, &str); 23] = [
        ("human.pedestrian.adult", "Adult subcategory."),
        ("human.pedestrian.child", "Child subcategory."),
        ("human.pedestrian.wheelchair", "Wheelchairs."),
        ("human.pedestrian.stroller", "Strollers."),
        ("human.pedestrian.personal_mobility", "A small electric or self-propelled vehicle."),
        ("human.pedestrian.police_officer", "Police officer."),
        ("human.pedestrian.construction_worker", "Construction worker"),
        ("animal", "All animals, e.g. cats, rats, dogs, deer, birds."),
        ("vehicle.car", "Vehicle designed primarily for personal use, e.g. sedans, hatch-backs, SUVs."),
        ("vehicle.motorcycle", "Gasoline or electric powered 2-wheeled vehicle."),
        ("vehicle.bicycle", "Human or electric powered 2-wheeled vehicle designed to travel at lower speeds."),
        ("vehicle.bus.bendy", "Bendy bus subcategory."),
        ("vehicle.bus.rigid", "Rigid bus subcategory."),
        ("vehicle.truck", "Vehicles primarily designed to haul cargo including pick-ups, lorrys, trucks."),
        ("vehicle.construction", "Vehicles primarily designed for construction."),
        ("vehicle.emergency.ambulance", "All types of ambulances."),
        ("vehicle.emergency.police", "All types of police vehicles."),
        ("vehicle.trailer", "Any vehicle trailer."),
        ("movable_object.barrier", "Temporary road barrier placed in the scene in order to redirect traffic."),
        ("movable_object.trafficcone", "All types of traffic cone."),
        ("movable_object.pushable_pullable", "Objects that a pedestrian may push or pull."),
        ("movable_object.debris", "Movable object that is left on the driveable surface."),
        ("static_object.bicycle_rack", "Area or device intended to park or secure the bicycles in a row."),
    ];
    C.iter()
        .map(|&(name, d)| Category { token: name_token(name), name: name.into(), description: d.into(), index: None })
        .collect()
}

/// The 8 attributes of nuScenes v1.0.
pub fn attributes() -> Vec<Attribute> {
    const A: [(&str, &str); 8] = [
        ("vehicle.moving", "Vehicle is moving."),
        (
            "vehicle.stopped",
            "Vehicle, with a driver/rider in/on it, is currently stationary but has an intent to move.",
        ),
        ("vehicle.parked", "Vehicle is stationary (usually for longer duration) with no immediate intent to move."),
        ("cycle.with_rider", "There is a rider on the bicycle or motorcycle."),
        ("cycle.without_rider", "There is NO rider on the bicycle or motorcycle."),
        ("pedestrian.sitting_lying_down", "The human is sitting or lying down."),
        ("pedestrian.standing", "The human is standing."),
        ("pedestrian.moving", "The human is moving."),
    ];
    A.iter().map(|&(name, d)| Attribute { token: name_token(name), name: name.into(), description: d.into() }).collect()
}

/// The 4 visibility levels of nuScenes v1.0 (tokens "1".."4", as in the real table).
pub fn visibilities() -> Vec<Visibility> {
    const V: [(&str, &str); 4] = [
        ("v0-40", "visibility of whole object is between 0 and 40%"),
        ("v40-60", "visibility of whole object is between 40 and 60%"),
        ("v60-80", "visibility of whole object is between 60 and 80%"),
        ("v80-100", "visibility of whole object is between 80 and 100%"),
    ];
    V.iter()
        .enumerate()
        .map(|(i, &(level, d))| Visibility { description: d.into(), token: (i + 1).to_string(), level: level.into() })
        .collect()
}
