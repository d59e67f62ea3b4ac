//! nuScenes RADAR_* point clouds: PCD v0.7 with an ASCII header and `DATA binary` (43 packed
//! little-endian bytes per point), parsed by keyword; trailing bytes after the points are ignored.

use std::path::Path;

use kpbev_core::RadarPoint;

/// One radar return with every field of the file (sensor frame).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PcdPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub dyn_prop: i8,
    pub id: i16,
    pub rcs: f32,
    pub vx: f32,
    pub vy: f32,
    pub vx_comp: f32,
    pub vy_comp: f32,
    pub is_quality_valid: i8,
    pub ambig_state: i8,
    pub x_rms: i8,
    pub y_rms: i8,
    pub invalid_state: i8,
    pub pdh0: i8,
    pub vx_rms: i8,
    pub vy_rms: i8,
}

/// Bytes per point of the nuScenes radar layout.
pub const POINT_BYTES: usize = 43;
const FIELDS: &str = "x y z dyn_prop id rcs vx vy vx_comp vy_comp is_quality_valid ambig_state x_rms y_rms invalid_state pdh0 vx_rms vy_rms";

impl PcdPoint {
    /// The devkit's default filters: invalid_state == 0, dyn_prop in 0..=6, ambig_state == 3.
    pub fn passes_default_filters(&self) -> bool {
        self.invalid_state == 0 && (0..=6).contains(&self.dyn_prop) && self.ambig_state == 3
    }

    /// Radial velocity in the sensor frame, positive when receding:
    /// `(x · vx_comp + y · vy_comp) / ‖(x, y)‖`.
    pub fn radial_velocity(&self) -> f32 {
        let r = (self.x * self.x + self.y * self.y).sqrt();
        if r > 0.0 {
            (self.x * self.vx_comp + self.y * self.vy_comp) / r
        } else {
            0.0
        }
    }

    /// The point as the detector takes it.
    pub fn radar_point(&self) -> RadarPoint {
        RadarPoint { x: self.x, y: self.y, v_r: self.radial_velocity(), rcs: self.rcs }
    }
}

/// Parses a radar PCD file's bytes.
pub fn parse(bytes: &[u8]) -> Result<Vec<PcdPoint>, String> {
    let mut pos = 0usize;
    let mut points = None;
    let mut fields_ok = false;
    loop {
        let end = bytes[pos..].iter().position(|&b| b == b'\n').ok_or("header without a DATA line")? + pos;
        let line = std::str::from_utf8(&bytes[pos..end]).map_err(|_| "header is not text")?.trim();
        pos = end + 1;
        let (key, rest) = line.split_once(' ').unwrap_or((line, ""));
        match key {
            "FIELDS" => fields_ok = rest.trim() == FIELDS,
            "SIZE" if rest.trim() != "4 4 4 1 2 4 4 4 4 4 1 1 1 1 1 1 1 1" => {
                return Err(format!("unexpected SIZE {rest:?}"));
            }
            "HEIGHT" if rest.trim() != "1" => return Err(format!("HEIGHT {rest:?}, expected 1")),
            "POINTS" => points = Some(rest.trim().parse::<usize>().map_err(|_| format!("bad POINTS {rest:?}"))?),
            "DATA" => {
                if rest.trim() != "binary" {
                    return Err(format!("DATA {rest:?}, expected binary"));
                }
                break;
            }
            _ => {}
        }
    }
    if !fields_ok {
        return Err("FIELDS are not the nuScenes radar layout".into());
    }
    let n = points.ok_or("no POINTS line")?;
    let body = &bytes[pos..];
    if n.checked_mul(POINT_BYTES).is_none_or(|need| body.len() < need) {
        return Err(format!("{} data bytes for {n} points of {POINT_BYTES}", body.len()));
    }
    let mut out = Vec::with_capacity(n);
    for rec in body.chunks_exact(POINT_BYTES).take(n) {
        let f = |o: usize| f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]);
        let b = |o: usize| rec[o] as i8;
        let p = PcdPoint {
            x: f(0),
            y: f(4),
            z: f(8),
            dyn_prop: b(12),
            id: i16::from_le_bytes([rec[13], rec[14]]),
            rcs: f(15),
            vx: f(19),
            vy: f(23),
            vx_comp: f(27),
            vy_comp: f(31),
            is_quality_valid: b(35),
            ambig_state: b(36),
            x_rms: b(37),
            y_rms: b(38),
            invalid_state: b(39),
            pdh0: b(40),
            vx_rms: b(41),
            vy_rms: b(42),
        };
        out.push(p);
    }
    // The devkit treats a cloud whose first point has a NaN as empty.
    if out.first().is_some_and(|p| [p.x, p.y, p.z, p.rcs, p.vx, p.vy, p.vx_comp, p.vy_comp].iter().any(|v| v.is_nan()))
    {
        out.clear();
    }
    Ok(out)
}

/// Reads and parses a radar PCD file.
pub fn read(path: &Path) -> Result<Vec<PcdPoint>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse(&bytes).map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A header of the nuScenes radar layout claiming `points` points.
    fn header(points: &str) -> Vec<u8> {
        format!(
            "VERSION 0.7\nFIELDS {FIELDS}\nSIZE 4 4 4 1 2 4 4 4 4 4 1 1 1 1 1 1 1 1\nHEIGHT 1\nPOINTS {points}\nDATA binary\n"
        )
        .into_bytes()
    }

    #[test]
    fn a_point_count_beyond_the_body_is_an_error_not_an_overflow() {
        for points in ["3", "428994048225803526", &usize::MAX.to_string()] {
            let mut b = header(points);
            b.extend_from_slice(&[0u8; 2]);
            let e = parse(&b).unwrap_err();
            assert!(e.contains("data bytes"), "POINTS {points}: {e}");
        }
        let mut b = header("1");
        b.extend_from_slice(&[0u8; POINT_BYTES]);
        assert_eq!(parse(&b).unwrap().len(), 1);
    }
}
