//! View-of-Delft radar (`radar/training/velodyne/NNNNN.bin`): little-endian f32 × 7 per point,
//! `[x, y, z, RCS, v_r, v_r_compensated, time]` in the radar frame. The detector takes x, y,
//! the compensated radial velocity and the RCS (z dropped, as for Astyx).

use std::path::Path;

use kpbev_core::RadarPoint;

/// One View-of-Delft radar return with every field of the file.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VodPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub rcs: f32,
    pub v_r: f32,
    pub v_r_compensated: f32,
    pub time: f32,
}

impl VodPoint {
    /// The point as the detector takes it (compensated radial velocity).
    pub fn radar_point(&self) -> RadarPoint {
        RadarPoint { x: self.x, y: self.y, v_r: self.v_r_compensated, rcs: self.rcs }
    }
}

/// Bytes per point.
pub const POINT_BYTES: usize = 28;

/// Parses a radar `.bin`: a whole number of 28-byte records.
pub fn parse(bytes: &[u8]) -> Result<Vec<VodPoint>, String> {
    if !bytes.len().is_multiple_of(POINT_BYTES) {
        return Err(format!("{} bytes is not a whole number of {POINT_BYTES}-byte points", bytes.len()));
    }
    Ok(bytes
        .chunks_exact(POINT_BYTES)
        .map(|r| {
            let f = |i: usize| f32::from_le_bytes([r[4 * i], r[4 * i + 1], r[4 * i + 2], r[4 * i + 3]]);
            VodPoint { x: f(0), y: f(1), z: f(2), rcs: f(3), v_r: f(4), v_r_compensated: f(5), time: f(6) }
        })
        .collect())
}

/// Reads the radar points of frame `id` under a View-of-Delft root.
pub fn read_points(root: &Path, id: u32) -> Result<Vec<VodPoint>, String> {
    let path = root.join("radar/training/velodyne").join(format!("{id:05}.bin"));
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse(&bytes).map_err(|e| format!("{}: {e}", path.display()))
}
