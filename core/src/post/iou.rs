//! Rotated bird's-eye-view intersection over union.
//!
//! The intersection of two oriented rectangles is found by Sutherland–Hodgman clipping of one
//! rectangle against the four edges of the other, in the clipping rectangle's own frame (where
//! its edges are the axis-aligned lines `x = ±l/2`, `y = ±w/2`, so every clip is against an exact
//! bound), in `f64`, with fixed-size buffers and a shoelace area. Nothing allocates, nothing
//! panics, and every loop is bounded by a small constant.

use libm::{cos, cosf, sin, sinf, sqrt};

use crate::error::prefix;

/// An oriented box in the BEV plane: centre (m), yaw (rad, counter-clockwise from +x), length
/// along the heading, width across it (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BevBox {
    /// Centre, x (m).
    pub x: f32,
    /// Centre, y (m).
    pub y: f32,
    /// Heading (rad), counter-clockwise from +x.
    pub yaw: f32,
    /// Extent along the heading (m).
    pub length: f32,
    /// Extent across the heading (m).
    pub width: f32,
}

impl BevBox {
    /// The four corners, counter-clockwise (for positive length and width): front-right,
    /// front-left, rear-left, rear-right, where "front" is the heading direction. Computed in
    /// `f32`; values beyond the `f32` range overflow to infinities as usual.
    pub fn corners(&self) -> [[f32; 2]; 4] {
        let (s, c) = (sinf(self.yaw), cosf(self.yaw));
        let (hl, hw) = (0.5 * self.length, 0.5 * self.width);
        // Half-vectors along the heading and to the left of it.
        let (fx, fy) = (c * hl, s * hl);
        let (lx, ly) = (-s * hw, c * hw);
        let (x, y) = (self.x, self.y);
        [[x + fx - lx, y + fy - ly], [x + fx + lx, y + fy + ly], [x - fx + lx, y - fy + ly], [x - fx - lx, y - fy - ly]]
    }

    /// `length * width` (m²) for a valid box (all fields finite, length and width > 0), else 0.
    pub fn area(&self) -> f32 {
        if self.is_valid() {
            self.length * self.width
        } else {
            0.0
        }
    }

    /// All fields finite, length and width strictly positive.
    fn is_valid(&self) -> bool {
        self.x.is_finite()
            && self.y.is_finite()
            && self.yaw.is_finite()
            && self.length.is_finite()
            && self.width.is_finite()
            && self.length > 0.0
            && self.width > 0.0
    }

    fn bits(&self) -> [u32; 5] {
        [self.x.to_bits(), self.y.to_bits(), self.yaw.to_bits(), self.length.to_bits(), self.width.to_bits()]
    }

    fn area64(&self) -> f64 {
        // Exact: a product of two 24-bit mantissas fits in 53 bits.
        f64::from(self.length) * f64::from(self.width)
    }
}

/// Capacity of a clipping buffer. Clipping a convex polygon by a half-plane adds at most one
/// vertex (4 → 8 after four clips); the rest is headroom for rounding near degenerate input.
const CAP: usize = 16;

type Poly = [[f64; 2]; CAP];

/// Intersection over union of two oriented boxes, exact up to floating-point rounding (computed in
/// `f64`), in [0, 1]; 0 when either box has zero, negative or non-finite size or any value is
/// non-finite; exactly 1 for bitwise-equal valid boxes. Symmetric: `rotated_iou(a, b)` and
/// `rotated_iou(b, a)` are equal bit for bit (the arguments are put in a canonical order first).
pub fn rotated_iou(a: &BevBox, b: &BevBox) -> f32 {
    if !a.is_valid() || !b.is_valid() {
        return 0.0;
    }
    let (ba, bb) = (a.bits(), b.bits());
    if ba == bb {
        return 1.0;
    }
    // Canonical order: the larger box clips the smaller one (the clipped polygon then lies in the
    // larger box's frame, bounded by its extents); equal areas are ordered by bit pattern.
    let (area_a, area_b) = (a.area64(), b.area64());
    let a_clips = if area_a != area_b { area_a > area_b } else { ba < bb };
    let (clip, subj, area_c, area_s) = if a_clips { (a, b, area_a, area_b) } else { (b, a, area_b, area_a) };

    let dx = f64::from(subj.x) - f64::from(clip.x);
    let dy = f64::from(subj.y) - f64::from(clip.y);
    let (cl, cw) = (f64::from(clip.length), f64::from(clip.width));
    let (sl, sw) = (f64::from(subj.length), f64::from(subj.width));

    // Bounding circles that do not meet: the boxes share at most a point.
    let reach = 0.5 * (sqrt(cl * cl + cw * cw) + sqrt(sl * sl + sw * sw));
    if dx * dx + dy * dy > reach * reach {
        return 0.0;
    }

    // The subject's corners in the clipping box's frame.
    let clip_yaw = f64::from(clip.yaw);
    let (sc, cc) = (sin(clip_yaw), cos(clip_yaw));
    let px = dx * cc + dy * sc;
    let py = -dx * sc + dy * cc;
    let rel = f64::from(subj.yaw) - clip_yaw;
    let (sr, cr) = (sin(rel), cos(rel));
    let (hl, hw) = (0.5 * sl, 0.5 * sw);
    let (fx, fy) = (cr * hl, sr * hl);
    let (lx, ly) = (-sr * hw, cr * hw);

    let mut poly: Poly = [[0.0; 2]; CAP];
    let mut tmp: Poly = [[0.0; 2]; CAP];
    let start = [
        [px + fx - lx, py + fy - ly],
        [px + fx + lx, py + fy + ly],
        [px - fx + lx, py - fy + ly],
        [px - fx - lx, py - fy - ly],
    ];
    for (dst, src) in poly.iter_mut().zip(start.iter()) {
        *dst = *src;
    }
    let mut n = start.len();

    // The clipping box is [-hl, hl] x [-hw, hw]: keep x <= hl, x >= -hl, y <= hw, y >= -hw.
    let (chl, chw) = (0.5 * cl, 0.5 * cw);
    let planes = [(Axis::X, 1.0, chl), (Axis::X, -1.0, chl), (Axis::Y, 1.0, chw), (Axis::Y, -1.0, chw)];
    for &(axis, sign, bound) in planes.iter() {
        n = clip_half_plane(prefix(&poly, n, "rotated_iou: polygon beyond its buffer"), &mut tmp, axis, sign, bound);
        core::mem::swap(&mut poly, &mut tmp);
        if n < 3 {
            return 0.0;
        }
    }

    let inter = shoelace(prefix(&poly, n, "rotated_iou: polygon beyond its buffer"));
    let inter = inter.max(0.0).min(area_c.min(area_s));
    let union = area_c + area_s - inter;
    if union <= 0.0 || !inter.is_finite() || !union.is_finite() {
        return 0.0;
    }
    let iou = (inter / union) as f32;
    if iou.is_finite() {
        iou.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[derive(Clone, Copy)]
enum Axis {
    X,
    Y,
}

/// Keeps the part of the convex polygon `input` where `sign * p.axis <= bound` and writes it to
/// `out`; returns its vertex count (at most `CAP`: vertices beyond are dropped, which only rounding
/// on degenerate input could ever ask for).
fn clip_half_plane(input: &[[f64; 2]], out: &mut Poly, axis: Axis, sign: f64, bound: f64) -> usize {
    let coord = |p: &[f64; 2]| match axis {
        Axis::X => p[0],
        Axis::Y => p[1],
    };
    // Signed distance inside the half-plane: >= 0 inside.
    let dist = |p: &[f64; 2]| bound - sign * coord(p);
    let mut n = 0usize;
    let mut push = |p: [f64; 2], n: &mut usize| {
        if let Some(slot) = out.get_mut(*n) {
            *slot = p;
            *n += 1;
        }
    };
    let Some(&last) = input.last() else {
        return 0;
    };
    let mut prev = last;
    let mut d_prev = dist(&prev);
    for &cur in input.iter() {
        let d_cur = dist(&cur);
        let prev_in = d_prev >= 0.0;
        let cur_in = d_cur >= 0.0;
        if prev_in != cur_in {
            // Opposite signs, so the denominator is nonzero and t lies in [0, 1].
            let t = d_prev / (d_prev - d_cur);
            let on_line = sign * bound;
            let p = match axis {
                Axis::X => [on_line, prev[1] + t * (cur[1] - prev[1])],
                Axis::Y => [prev[0] + t * (cur[0] - prev[0]), on_line],
            };
            push(p, &mut n);
        }
        if cur_in {
            push(cur, &mut n);
        }
        prev = cur;
        d_prev = d_cur;
    }
    n
}

/// Signed area of a polygon (positive when counter-clockwise).
fn shoelace(poly: &[[f64; 2]]) -> f64 {
    let Some(&last) = poly.last() else {
        return 0.0;
    };
    let mut prev = last;
    let mut twice = 0.0;
    for &cur in poly.iter() {
        twice += prev[0] * cur[1] - cur[0] * prev[1];
        prev = cur;
    }
    0.5 * twice
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use core::f64::consts::PI;
    use std::vec::Vec;

    use crate::test_rng::Rng;

    fn bx(x: f64, y: f64, yaw: f64, length: f64, width: f64) -> BevBox {
        BevBox { x: x as f32, y: y as f32, yaw: yaw as f32, length: length as f32, width: width as f32 }
    }

    fn random_box(r: &mut Rng) -> BevBox {
        let yaw = if r.below(8) == 0 { r.range(-50.0, 50.0) } else { r.range(-PI, PI) };
        bx(r.range(-4.0, 4.0), r.range(-4.0, 4.0), yaw, r.range(0.2, 6.0), r.range(0.2, 6.0))
    }

    // ---- Independent oracle: vertex enumeration in f64. ----

    fn corners64(b: &BevBox) -> [[f64; 2]; 4] {
        let (x, y, yaw) = (f64::from(b.x), f64::from(b.y), f64::from(b.yaw));
        let (l, w) = (f64::from(b.length), f64::from(b.width));
        let (s, c) = (yaw.sin(), yaw.cos());
        // Local (±l/2, ±w/2), rotated and translated, counter-clockwise.
        let local = [[0.5 * l, -0.5 * w], [0.5 * l, 0.5 * w], [-0.5 * l, 0.5 * w], [-0.5 * l, -0.5 * w]];
        let mut out = [[0.0; 2]; 4];
        for (o, p) in out.iter_mut().zip(local.iter()) {
            *o = [x + c * p[0] - s * p[1], y + s * p[0] + c * p[1]];
        }
        out
    }

    fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    }

    fn inside_rect(p: [f64; 2], rect: &[[f64; 2]; 4], tol: f64) -> bool {
        (0..4).all(|i| {
            let (a, b) = (rect[i], rect[(i + 1) % 4]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            cross(a, b, p) >= -tol * len
        })
    }

    fn seg_intersection(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> Option<[f64; 2]> {
        let r = [p2[0] - p1[0], p2[1] - p1[1]];
        let s = [q2[0] - q1[0], q2[1] - q1[1]];
        let denom = r[0] * s[1] - r[1] * s[0];
        let scale = (r[0].hypot(r[1])) * (s[0].hypot(s[1]));
        if denom.abs() <= 1e-12 * scale {
            return None; // parallel: any overlap is found by the corner tests
        }
        let qp = [q1[0] - p1[0], q1[1] - p1[1]];
        let t = (qp[0] * s[1] - qp[1] * s[0]) / denom;
        let u = (qp[0] * r[1] - qp[1] * r[0]) / denom;
        let eps = 1e-12;
        if (-eps..=1.0 + eps).contains(&t) && (-eps..=1.0 + eps).contains(&u) {
            Some([p1[0] + t * r[0], p1[1] + t * r[1]])
        } else {
            None
        }
    }

    fn oracle_inter(a: &BevBox, b: &BevBox) -> f64 {
        let (ca, cb) = (corners64(a), corners64(b));
        let tol = 1e-9;
        let mut pts: Vec<[f64; 2]> = Vec::new();
        pts.extend(ca.iter().copied().filter(|&p| inside_rect(p, &cb, tol)));
        pts.extend(cb.iter().copied().filter(|&p| inside_rect(p, &ca, tol)));
        for i in 0..4 {
            for j in 0..4 {
                if let Some(p) = seg_intersection(ca[i], ca[(i + 1) % 4], cb[j], cb[(j + 1) % 4]) {
                    pts.push(p);
                }
            }
        }
        if pts.len() < 3 {
            return 0.0;
        }
        let n = pts.len() as f64;
        let cx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
        let cy = pts.iter().map(|p| p[1]).sum::<f64>() / n;
        pts.sort_by(|p, q| (p[1] - cy).atan2(p[0] - cx).total_cmp(&(q[1] - cy).atan2(q[0] - cx)));
        let mut twice = 0.0;
        for i in 0..pts.len() {
            let (p, q) = (pts[i], pts[(i + 1) % pts.len()]);
            twice += p[0] * q[1] - q[0] * p[1];
        }
        0.5 * twice.abs()
    }

    fn oracle_iou(a: &BevBox, b: &BevBox) -> f64 {
        let aa = f64::from(a.length) * f64::from(a.width);
        let ab = f64::from(b.length) * f64::from(b.width);
        let inter = oracle_inter(a, b).min(aa.min(ab));
        inter / (aa + ab - inter)
    }

    /// Checks one pair against the oracle, symmetry and range; returns the IoU.
    fn check(a: &BevBox, b: &BevBox, what: &str) -> f32 {
        let got = rotated_iou(a, b);
        let rev = rotated_iou(b, a);
        assert_eq!(got.to_bits(), rev.to_bits(), "{what}: asymmetric {got} vs {rev} for {a:?} {b:?}");
        assert!((0.0..=1.0).contains(&got), "{what}: out of range {got} for {a:?} {b:?}");
        let want = oracle_iou(a, b);
        assert!((f64::from(got) - want).abs() <= 1e-4, "{what}: got {got}, oracle {want} for {a:?} {b:?}");
        got
    }

    #[test]
    fn corners_are_ccw_and_match_area() {
        let mut r = Rng(1);
        for _ in 0..200 {
            let b = random_box(&mut r);
            let c = b.corners();
            let mut twice = 0.0f64;
            for i in 0..4 {
                let (p, q) = (c[i], c[(i + 1) % 4]);
                twice += f64::from(p[0]) * f64::from(q[1]) - f64::from(q[0]) * f64::from(p[1]);
            }
            let area = f64::from(b.area());
            assert!(twice > 0.0, "not counter-clockwise: {b:?}");
            assert!((0.5 * twice - area).abs() <= 1e-4 * area.max(1.0), "{b:?}");
            // Front corners lie ahead of the centre along the heading.
            let (hx, hy) = (f64::from(b.yaw).cos(), f64::from(b.yaw).sin());
            let ahead = |p: [f32; 2]| (f64::from(p[0]) - f64::from(b.x)) * hx + (f64::from(p[1]) - f64::from(b.y)) * hy;
            assert!(ahead(c[0]) > 0.0 && ahead(c[1]) > 0.0 && ahead(c[2]) < 0.0 && ahead(c[3]) < 0.0);
        }
        let axis = bx(1.0, 2.0, 0.0, 4.0, 2.0);
        assert_eq!(axis.corners(), [[3.0, 1.0], [3.0, 3.0], [-1.0, 3.0], [-1.0, 1.0]]);
        assert_eq!(axis.area(), 8.0);
        assert_eq!(bx(0.0, 0.0, 0.0, -1.0, 2.0).area(), 0.0);
        assert_eq!(bx(f64::NAN, 0.0, 0.0, 1.0, 2.0).area(), 0.0);
    }

    #[test]
    fn random_pairs_match_oracle() {
        let mut r = Rng(0x5eed);
        let mut overlapping = 0;
        for _ in 0..3000 {
            let a = random_box(&mut r);
            let b = random_box(&mut r);
            if check(&a, &b, "random") > 0.0 {
                overlapping += 1;
            }
        }
        // The generator must actually exercise partial overlaps.
        assert!(overlapping > 1000, "only {overlapping} overlapping pairs");
    }

    #[test]
    fn near_pairs_match_oracle() {
        // Same-sized boxes with small offsets and rotations: IoU spread over (0, 1].
        let mut r = Rng(77);
        for _ in 0..2000 {
            let a = random_box(&mut r);
            let b = bx(
                f64::from(a.x) + r.range(-0.5, 0.5),
                f64::from(a.y) + r.range(-0.5, 0.5),
                f64::from(a.yaw) + r.range(-0.3, 0.3),
                f64::from(a.length) * r.range(0.8, 1.2),
                f64::from(a.width) * r.range(0.8, 1.2),
            );
            check(&a, &b, "near");
        }
    }

    #[test]
    fn identical_and_equivalent_boxes() {
        let mut r = Rng(2);
        for _ in 0..500 {
            let a = random_box(&mut r);
            assert_eq!(rotated_iou(&a, &a), 1.0, "{a:?}");
            let copy = a;
            assert_eq!(rotated_iou(&a, &copy), 1.0);
            let (x, y, yaw) = (f64::from(a.x), f64::from(a.y), f64::from(a.yaw));
            let (l, w) = (f64::from(a.length), f64::from(a.width));
            for (what, b) in [
                ("yaw+pi", bx(x, y, yaw + PI, l, w)),
                ("yaw-pi", bx(x, y, yaw - PI, l, w)),
                ("yaw+2pi", bx(x, y, yaw + 2.0 * PI, l, w)),
                ("yaw+pi/2 swapped", bx(x, y, yaw + 0.5 * PI, w, l)),
                ("yaw-pi/2 swapped", bx(x, y, yaw - 0.5 * PI, w, l)),
            ] {
                let got = check(&a, &b, what);
                assert!((1.0 - got).abs() <= 1e-5, "{what}: {got} for {a:?} {b:?}");
            }
        }
        // Axis-aligned duplicates at exact quarter turns.
        let a = bx(0.5, -1.25, 0.0, 4.0, 2.0);
        for (yaw, l, w) in [(0.5 * PI, 2.0, 4.0), (PI, 4.0, 2.0), (-0.5 * PI, 2.0, 4.0), (1.5 * PI, 2.0, 4.0)] {
            let b = bx(0.5, -1.25, yaw, l, w);
            let got = check(&a, &b, "quarter turn");
            assert!((1.0 - got).abs() <= 1e-5, "{got}");
        }
        // -0.0 vs 0.0 is the same box, not bitwise equal.
        let z = bx(0.0, 0.0, 0.0, 1.0, 1.0);
        let nz = BevBox { x: -0.0, y: -0.0, yaw: -0.0, ..z };
        assert_eq!(rotated_iou(&z, &nz), 1.0);
    }

    #[test]
    fn contained_boxes() {
        let mut r = Rng(3);
        for _ in 0..1000 {
            let big = random_box(&mut r);
            let (bl, bw) = (f64::from(big.length), f64::from(big.width));
            let m = bl.min(bw);
            // A small box whose circumscribed circle fits inside the big box.
            let (sl, sw) = (r.range(0.05, 0.35) * m, r.range(0.05, 0.35) * m);
            let rad = 0.5 * sl.hypot(sw);
            let u = r.range(-1.0, 1.0) * (0.5 * bl - rad);
            let v = r.range(-1.0, 1.0) * (0.5 * bw - rad);
            let (s, c) = (f64::from(big.yaw).sin(), f64::from(big.yaw).cos());
            let small =
                bx(f64::from(big.x) + c * u - s * v, f64::from(big.y) + s * u + c * v, r.range(-PI, PI), sl, sw);
            let got = check(&big, &small, "contained");
            let want = f64::from(small.length) * f64::from(small.width) / (bl * bw);
            assert!((f64::from(got) - want).abs() <= 1e-5, "contained: {got} vs {want}");
        }
    }

    #[test]
    fn touching_boxes() {
        let mut r = Rng(4);
        for i in 0..1000 {
            let a = if i % 4 == 0 {
                // Axis-aligned, where touching is exact.
                let q = r.below(4) as f64 * 0.5 * PI;
                bx(r.range(-4.0, 4.0), r.range(-4.0, 4.0), q, r.range(0.2, 6.0), r.range(0.2, 6.0))
            } else {
                random_box(&mut r)
            };
            let (l, w, yaw) = (f64::from(a.length), f64::from(a.width), f64::from(a.yaw));
            let (s, c) = (yaw.sin(), yaw.cos());
            let at = |u: f64, v: f64| (f64::from(a.x) + c * u - s * v, f64::from(a.y) + s * u + c * v);
            // Shares the whole front edge.
            let (x, y) = at(l, 0.0);
            let edge = bx(x, y, yaw, l, w);
            // Shares part of a side edge, sliding along it.
            let slide = r.range(-0.9, 0.9) * l;
            let (x, y) = at(slide, w);
            let side = bx(x, y, yaw, l, w);
            // Shares only the front-left corner, with another size.
            let (l2, w2) = (r.range(0.2, 6.0), r.range(0.2, 6.0));
            let (x, y) = at(0.5 * (l + l2), 0.5 * (w + w2));
            let corner = bx(x, y, yaw, l2, w2);
            for (what, b) in [("edge", edge), ("side", side), ("corner", corner)] {
                let got = check(&a, &b, what);
                assert!(got <= 1e-4, "{what}: {got}");
            }
        }
        // Exactly representable touching boxes: IoU exactly 0.
        let a = bx(0.0, 0.0, 0.0, 2.0, 2.0);
        assert_eq!(rotated_iou(&a, &bx(2.0, 0.0, 0.0, 2.0, 2.0)), 0.0);
        assert_eq!(rotated_iou(&a, &bx(2.0, 2.0, 0.0, 2.0, 2.0)), 0.0);
        assert_eq!(rotated_iou(&a, &bx(0.0, 1.5, 0.0, 4.0, 1.0)), 0.0);
        // A diamond touching the square's corner with its own corner.
        let d = bx(1.0 + core::f64::consts::SQRT_2, 1.0, 0.25 * PI, 2.0, 2.0);
        check(&a, &d, "diamond corner");
    }

    #[test]
    fn disjoint_boxes() {
        let mut r = Rng(5);
        for _ in 0..500 {
            let a = random_box(&mut r);
            let mut b = random_box(&mut r);
            b.x = a.x + 20.0 * if r.below(2) == 0 { 1.0 } else { -1.0 };
            assert_eq!(check(&a, &b, "disjoint"), 0.0);
        }
        // Disjoint although the bounding circles overlap.
        let a = bx(0.0, 0.0, 0.0, 4.0, 0.5);
        let b = bx(0.0, 1.0, 0.0, 4.0, 0.5);
        assert_eq!(check(&a, &b, "parallel strips"), 0.0);
    }

    #[test]
    fn axis_aligned_exact() {
        let mut r = Rng(6);
        for _ in 0..1000 {
            // Quarter-step grid values: all arithmetic below is exact.
            let q = |r: &mut Rng, lo: u64, span: u64| (lo + r.below(span)) as f64 * 0.25;
            let a = bx(q(&mut r, 0, 40) - 5.0, q(&mut r, 0, 40) - 5.0, 0.0, q(&mut r, 1, 24), q(&mut r, 1, 24));
            let b = bx(q(&mut r, 0, 40) - 5.0, q(&mut r, 0, 40) - 5.0, 0.0, q(&mut r, 1, 24), q(&mut r, 1, 24));
            let ov = |c0: f32, h0: f32, c1: f32, h1: f32| {
                let (c0, h0, c1, h1) = (f64::from(c0), 0.5 * f64::from(h0), f64::from(c1), 0.5 * f64::from(h1));
                ((c0 + h0).min(c1 + h1) - (c0 - h0).max(c1 - h1)).max(0.0)
            };
            let inter = ov(a.x, a.length, b.x, b.length) * ov(a.y, a.width, b.y, b.width);
            let aa = f64::from(a.area());
            let ab = f64::from(b.area());
            let want = (inter / (aa + ab - inter)) as f32;
            let got = check(&a, &b, "axis-aligned");
            assert!((got - want).abs() <= 1e-6, "{got} vs {want} for {a:?} {b:?}");
        }
    }

    #[test]
    fn invalid_and_extreme_inputs() {
        let ok = bx(0.0, 0.0, 0.3, 2.0, 1.0);
        let bad = [
            BevBox { length: 0.0, ..ok },
            BevBox { width: 0.0, ..ok },
            BevBox { length: -2.0, ..ok },
            BevBox { width: -1.0, length: -2.0, ..ok },
            BevBox { x: f32::NAN, ..ok },
            BevBox { y: f32::INFINITY, ..ok },
            BevBox { yaw: f32::NAN, ..ok },
            BevBox { yaw: f32::NEG_INFINITY, ..ok },
            BevBox { length: f32::INFINITY, ..ok },
            BevBox { width: f32::NAN, ..ok },
        ];
        for b in bad.iter() {
            assert_eq!(rotated_iou(&ok, b), 0.0, "{b:?}");
            assert_eq!(rotated_iou(b, &ok), 0.0, "{b:?}");
            assert_eq!(rotated_iou(b, b), 0.0, "{b:?}");
        }
        // Extremes: finite but huge or tiny values never panic and stay in range.
        let vals = [0.0, -0.0, 1e-45, 1e-30, 1.0, 3.0, 1e10, 1e30, f32::MAX, -f32::MAX, f32::MIN_POSITIVE];
        let mut r = Rng(8);
        for _ in 0..5000 {
            let mut pick = || {
                let v = vals[r.below(vals.len() as u64) as usize];
                if r.below(2) == 0 {
                    v
                } else {
                    -v
                }
            };
            let a = BevBox { x: pick(), y: pick(), yaw: pick(), length: pick(), width: pick() };
            let b = BevBox { x: pick(), y: pick(), yaw: pick(), length: pick(), width: pick() };
            let got = rotated_iou(&a, &b);
            assert!((0.0..=1.0).contains(&got), "{got} for {a:?} {b:?}");
            assert_eq!(got.to_bits(), rotated_iou(&b, &a).to_bits());
        }
        // Huge but comparable boxes still give sensible values.
        let h = bx(1e30, -1e30, 0.0, 1e30, 1e30);
        let h2 = bx(1e30 + 5e29, -1e30, 0.0, 1e30, 1e30);
        let got = rotated_iou(&h, &h2);
        assert!((got - 1.0 / 3.0).abs() <= 1e-5, "{got}");
        // Tiny boxes too.
        let t = bx(1e-20, 0.0, 0.0, 1e-20, 1e-20);
        let t2 = bx(1.5e-20, 0.0, 0.0, 1e-20, 1e-20);
        let got = rotated_iou(&t, &t2);
        assert!((got - 1.0 / 3.0).abs() <= 1e-5, "{got}");
    }

    #[test]
    fn monte_carlo_sanity() {
        let mut r = Rng(9);
        let pairs = [
            (bx(0.0, 0.0, 0.0, 4.0, 2.0), bx(1.0, 0.5, 0.7, 3.0, 1.5)),
            (bx(0.3, -0.2, 1.1, 4.5, 1.9), bx(0.0, 0.0, -0.4, 4.0, 2.2)),
            (bx(-1.0, 2.0, 2.5, 1.0, 5.0), bx(-0.5, 1.0, 0.1, 2.0, 2.0)),
            (bx(0.0, 0.0, 0.0, 2.0, 2.0), bx(0.0, 0.0, 0.25 * PI, 2.0, 2.0)),
        ];
        for (a, b) in pairs.iter() {
            // Sample the axis-aligned bounding box of `a`.
            let ca = corners64(a);
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for p in ca.iter() {
                x0 = x0.min(p[0]);
                x1 = x1.max(p[0]);
                y0 = y0.min(p[1]);
                y1 = y1.max(p[1]);
            }
            let local_in = |bb: &BevBox, p: [f64; 2]| {
                let (dx, dy) = (p[0] - f64::from(bb.x), p[1] - f64::from(bb.y));
                let (s, c) = (f64::from(bb.yaw).sin(), f64::from(bb.yaw).cos());
                let (u, v) = (dx * c + dy * s, -dx * s + dy * c);
                u.abs() <= 0.5 * f64::from(bb.length) && v.abs() <= 0.5 * f64::from(bb.width)
            };
            let samples = 200_000;
            let mut hits = 0u32;
            for _ in 0..samples {
                let p = [r.range(x0, x1), r.range(y0, y1)];
                if local_in(a, p) && local_in(b, p) {
                    hits += 1;
                }
            }
            let inter = f64::from(hits) / f64::from(samples) * (x1 - x0) * (y1 - y0);
            let aa = f64::from(a.area());
            let ab = f64::from(b.area());
            let est = inter / (aa + ab - inter);
            let got = f64::from(rotated_iou(a, b));
            assert!((got - est).abs() <= 0.01, "monte carlo {est} vs {got} for {a:?} {b:?}");
            assert!(got > 0.05, "pairs are chosen to overlap: {got}");
        }
        // Two 2 × 2 squares about one centre, one at 45°: the intersection is a regular octagon of
        // apothem 1, area 8 tan(π/8) = 8(√2 − 1).
        let sq = bx(0.0, 0.0, 0.0, 2.0, 2.0);
        let dia = bx(0.0, 0.0, 0.25 * PI, 2.0, 2.0);
        let inter = 8.0 * (core::f64::consts::SQRT_2 - 1.0);
        let want = inter / (8.0 - inter);
        assert!((f64::from(rotated_iou(&sq, &dia)) - want).abs() <= 1e-6);
    }
}
