//! `kpbev render`: a bird's-eye-view PNG of one frame — points coloured by radial velocity
//! (blue approaching, grey static, red receding), ground-truth boxes solid green, predictions
//! dashed orange with their scores, the grid extent, and optionally the anchors of each scale.

use kpbev_core::grid::anchors::{anchor_of, cell_of};
use kpbev_core::model::config::Grid;
use kpbev_core::{Detection, RadarPoint};

use crate::canvas::{Canvas, Rgb};

const BG: Rgb = [255, 255, 255];
const EXTENT: Rgb = [120, 120, 120];
const GT: Rgb = [20, 150, 40];
const PRED: Rgb = [180, 0, 180];
const ANCHOR: [Rgb; 4] = [[160, 160, 230], [150, 200, 150], [230, 180, 120], [200, 150, 200]];

/// A box to draw: centre, heading, length along it, width across (m).
#[derive(Clone, Copy, Debug)]
pub struct DrawBox {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    pub length: f32,
    pub width: f32,
}

impl From<&Detection> for DrawBox {
    fn from(d: &Detection) -> Self {
        DrawBox { x: d.x, y: d.y, yaw: d.yaw, length: d.length, width: d.width }
    }
}

/// What to draw.
pub struct Scene<'a> {
    pub grid: Grid,
    pub points: &'a [RadarPoint],
    pub ground_truth: &'a [DrawBox],
    pub predictions: &'a [(DrawBox, f32)],
    /// Scales whose anchors (non-empty cell centres) are drawn.
    pub anchor_scales: usize,
    /// Pixels per metre.
    pub scale: f32,
}

/// Maps metres to pixels: x up the image (forward), y to the left.
struct View {
    grid: Grid,
    s: f32,
    margin: f32,
    h: f32,
}

impl View {
    fn px(&self, x: f32, y: f32) -> (i64, i64) {
        let col = self.margin + (self.grid.y_max - y) * self.s;
        let row = self.margin + (self.grid.x_max - x) * self.s;
        let _ = self.h;
        (col.round() as i64, row.round() as i64)
    }
}

fn velocity_colour(v: f32) -> Rgb {
    let t = (v / 5.0).clamp(-1.0, 1.0);
    if t.abs() < 0.05 {
        [90, 90, 90]
    } else if t < 0.0 {
        [0, (120.0 * (1.0 + t)) as u8, 255]
    } else {
        [255, (120.0 * (1.0 - t)) as u8, 0]
    }
}

fn corners(b: &DrawBox) -> [(f32, f32); 4] {
    let (c, s) = (b.yaw.cos(), b.yaw.sin());
    let (hl, hw) = (b.length / 2.0, b.width / 2.0);
    [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)].map(|(u, v)| (b.x + c * u - s * v, b.y + s * u + c * v))
}

fn dashed(cv: &mut Canvas, a: (i64, i64), b: (i64, i64), c: Rgb) {
    let (dx, dy) = ((b.0 - a.0) as f32, (b.1 - a.1) as f32);
    let len = (dx * dx + dy * dy).sqrt().max(1.0);
    let steps = (len / 4.0).ceil() as i64;
    for i in (0..steps).step_by(2) {
        let t0 = i as f32 / steps as f32;
        let t1 = ((i + 1) as f32 / steps as f32).min(1.0);
        let p = (a.0 + (dx * t0) as i64, a.1 + (dy * t0) as i64);
        let q = (a.0 + (dx * t1) as i64, a.1 + (dy * t1) as i64);
        cv.line(p, q, 2, c);
    }
}

/// Draws the scene.
pub fn render(scene: &Scene<'_>) -> Canvas {
    let g = scene.grid;
    let margin = 20.0;
    let w = ((g.y_max - g.y_min) * scene.scale + 2.0 * margin) as usize;
    let h = ((g.x_max - g.x_min) * scene.scale + 2.0 * margin) as usize;
    let view = View { grid: g, s: scene.scale, margin, h: h as f32 };
    let mut cv = Canvas::new(w, h);
    cv.rect(0, 0, w as i64, h as i64, BG);
    // Anchors: the centres of the non-empty cells of each scale.
    for scale in (0..scene.anchor_scales.min(4)).rev() {
        let mut seen = std::collections::HashSet::new();
        for p in scene.points {
            if !(p.x >= g.x_min && p.x < g.x_max && p.y >= g.y_min && p.y < g.y_max) {
                continue;
            }
            let (ix, iy) = cell_of(&g, scale, p.x, p.y);
            if seen.insert((ix, iy)) {
                let a = anchor_of(&g, scale, ix, iy);
                let (cx, cy) = view.px(a[0], a[1]);
                let r = (1 + scale) as i64;
                cv.rect(cx - r, cy - r, 2 * r + 1, 2 * r + 1, ANCHOR[scale]);
            }
        }
    }
    // Grid extent.
    let c =
        [view.px(g.x_min, g.y_min), view.px(g.x_min, g.y_max), view.px(g.x_max, g.y_max), view.px(g.x_max, g.y_min)];
    for i in 0..4 {
        cv.line(c[i], c[(i + 1) % 4], 1, EXTENT);
    }
    for p in scene.points {
        let (x, y) = view.px(p.x, p.y);
        cv.rect(x - 1, y - 1, 3, 3, velocity_colour(p.v_r));
    }
    for b in scene.ground_truth {
        let k = corners(b).map(|(x, y)| view.px(x, y));
        for i in 0..4 {
            cv.line(k[i], k[(i + 1) % 4], 2, GT);
        }
    }
    for (b, score) in scene.predictions {
        let k = corners(b).map(|(x, y)| view.px(x, y));
        for i in 0..4 {
            dashed(&mut cv, k[i], k[(i + 1) % 4], PRED);
        }
        // Heading tick and score.
        let front = view.px(b.x + b.yaw.cos() * b.length / 2.0, b.y + b.yaw.sin() * b.length / 2.0);
        cv.line(view.px(b.x, b.y), front, 1, PRED);
        let (tx, ty) = k[0];
        cv.text(tx + 2, ty - 8, &format!("{:.2}", score), 1, PRED);
    }
    cv.text(4, 4, "kpbev bev: points by v_r, gt solid, predictions dashed", 1, [0, 0, 0]);
    cv
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_points_boxes_and_extent() {
        let grid = Grid { x_min: 0.0, x_max: 16.0, y_min: -8.0, y_max: 8.0, cell: 0.5 };
        let pts =
            [RadarPoint { x: 4.0, y: 0.0, v_r: -5.0, rcs: 0.0 }, RadarPoint { x: 10.0, y: 2.0, v_r: 6.0, rcs: 0.0 }];
        let gt = [DrawBox { x: 8.0, y: 0.0, yaw: 0.3, length: 4.0, width: 2.0 }];
        let pr = [(DrawBox { x: 12.0, y: -3.0, yaw: 0.0, length: 4.0, width: 2.0 }, 0.9)];
        let cv =
            render(&Scene { grid, points: &pts, ground_truth: &gt, predictions: &pr, anchor_scales: 2, scale: 10.0 });
        let count = |c: Rgb| {
            (0..cv.height).flat_map(|y| (0..cv.width).map(move |x| (x, y))).filter(|&(x, y)| cv.get(x, y) == c).count()
        };
        assert!(count(GT) > 50, "gt box drawn");
        assert!(count(PRED) > 30, "prediction drawn");
        assert!(count(EXTENT) > 100, "extent drawn");
        assert!(count(ANCHOR[0]) > 0 && count(ANCHOR[1]) > 0, "anchors drawn");
        // The approaching point is blue at its pixel.
        let (x, y) = View { grid, s: 10.0, margin: 20.0, h: 0.0 }.px(4.0, 0.0);
        assert_eq!(cv.get(x as usize, y as usize), velocity_colour(-5.0));
    }
}
