//! `kpbev render`: a bird's-eye-view PNG of one frame that explains itself. The plot: points
//! coloured by radial velocity (blue approaching, grey static, red receding), labels solid
//! green, predictions at or above the score threshold dashed magenta with their scores (those
//! below only on request, faint), the grid extent, the radar at the origin with its field of
//! view (outside it shaded), optionally the anchors of each scale. Around it: axes in metres
//! with ticks, labels and a light 10 m grid, a 10 m scale bar, a title (frame, model,
//! threshold) and a legend with the velocity colour bar. [`contact_sheet`] puts small
//! versions of several frames on one page.

use kpbev_core::internal::grid::anchors::{anchor_of, cell_of};
use kpbev_core::internal::model::config::Grid;
use kpbev_core::{Detection, RadarPoint};

use crate::canvas::{text_height, text_width, Canvas, Rgb, MAX_PIXELS};

const BG: Rgb = [255, 255, 255];
const INK: Rgb = [0, 0, 0];
const GRID_LINE: Rgb = [228, 228, 228];
const OUTSIDE_FOV: Rgb = [242, 242, 242];
const FOV: Rgb = [110, 110, 110];
const EXTENT: Rgb = [120, 120, 120];
const GT: Rgb = [20, 150, 40];
const PRED: Rgb = [180, 0, 180];
const PRED_LOW: Rgb = [230, 180, 230];
const ANCHOR: [Rgb; 4] = [[160, 160, 230], [150, 200, 150], [230, 180, 120], [200, 150, 200]];
/// The velocity (m/s) at which the colour scale saturates.
const V_MAX: f32 = 5.0;
/// Grid line, tick and scale-bar spacing (m).
const STEP_M: f32 = 10.0;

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
    /// Every prediction with its score; [`Scene::min_score`] picks those drawn.
    pub predictions: &'a [(DrawBox, f32)],
    /// Predictions below this score are left out (drawn faint with `all_scores`).
    pub min_score: f32,
    pub all_scores: bool,
    /// Scales whose anchors (non-empty cell centres) are drawn.
    pub anchor_scales: usize,
    /// Pixels per metre.
    pub scale: f32,
    /// What the frame is, e.g. `astyx frame 000331`.
    pub frame: String,
    /// The model's file name, when predictions come from one.
    pub model: Option<String>,
    /// Half the sensor's horizontal field of view (degrees); the sensor sits at the origin
    /// looking along +x. `None`: no sensor drawn.
    pub half_fov_deg: Option<f32>,
}

impl Scene<'_> {
    fn shown(&self) -> usize {
        self.predictions.iter().filter(|(_, s)| *s >= self.min_score).count()
    }
}

/// A pixel rectangle: left, top, width, height.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    pub x: i64,
    pub y: i64,
    pub w: i64,
    pub h: i64,
}

/// Where the parts of a full picture go, for a grid at `scale` pixels per metre.
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    pub width: usize,
    pub height: usize,
    pub plot: Rect,
    pub legend: Rect,
}

const LEFT: i64 = 56;
const TOP: i64 = 52;
const BOTTOM: i64 = 52;
const LEGEND_W: i64 = 250;

/// The full picture's layout: title on top, x axis on the left, y axis below, legend right.
pub fn layout(grid: &Grid, scale: f32) -> Layout {
    let (pw, ph) = plot_size(grid, scale);
    let plot = Rect { x: LEFT, y: TOP, w: pw, h: ph };
    let legend = Rect { x: LEFT + pw + 20, y: TOP, w: LEGEND_W, h: LEGEND_H };
    let width = (legend.x + legend.w + 10) as usize;
    let height = (TOP + ph.max(legend.h) + BOTTOM) as usize;
    Layout { width, height, plot, legend }
}

/// The plot's width and height (px) of a grid at `scale`, each at most [`MAX_PIXELS`] (a side
/// past it is refused by `Canvas::try_new` anyway; the cap keeps the layout's sums in range).
fn plot_size(grid: &Grid, scale: f32) -> (i64, i64) {
    let side = |m: f32| (m * scale).round().clamp(0.0, MAX_PIXELS as f32) as i64;
    (side(grid.y_max - grid.y_min), side(grid.x_max - grid.x_min))
}

/// Maps metres to pixels: x up the image (forward), y to the left.
struct View {
    grid: Grid,
    s: f32,
    ox: f32,
    oy: f32,
}

impl View {
    fn px(&self, x: f32, y: f32) -> (i64, i64) {
        let col = self.ox + (self.grid.y_max - y) * self.s;
        let row = self.oy + (self.grid.x_max - x) * self.s;
        (col.round() as i64, row.round() as i64)
    }
    /// The metric position of a pixel's centre.
    fn metres(&self, col: i64, row: i64) -> (f32, f32) {
        let x = self.grid.x_max - (row as f32 + 0.5 - self.oy) / self.s;
        let y = self.grid.y_max - (col as f32 + 0.5 - self.ox) / self.s;
        (x, y)
    }
    fn plot(&self) -> Rect {
        let (x0, y0) = self.px(self.grid.x_max, self.grid.y_max);
        let (x1, y1) = self.px(self.grid.x_min, self.grid.y_min);
        Rect { x: x0, y: y0, w: x1 - x0, h: y1 - y0 }
    }
}

/// The colour of a point with radial velocity `v` (m/s).
pub fn velocity_colour(v: f32) -> Rgb {
    let t = (v / V_MAX).clamp(-1.0, 1.0);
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

/// Multiples of [`STEP_M`] within `[lo, hi]`.
fn ticks(lo: f32, hi: f32) -> impl Iterator<Item = f32> {
    let first = (lo / STEP_M).ceil() as i64;
    let last = (hi / STEP_M).floor() as i64;
    (first..=last).map(|k| k as f32 * STEP_M)
}

/// Whether the sensor at the origin sees (x, y) within `half_fov_deg`.
fn in_fov(x: f32, y: f32, half_fov_deg: f32) -> bool {
    x > 0.0 && y.atan2(x).abs() <= half_fov_deg.to_radians()
}

/// The plot itself: background, FoV, grid lines, anchors, extent, points, boxes.
fn draw_plot(cv: &mut Canvas, view: &View, scene: &Scene<'_>, thumb: bool) {
    let g = scene.grid;
    let r = view.plot();
    cv.rect(r.x, r.y, r.w, r.h, BG);
    let sensor = scene.half_fov_deg.filter(|_| g.x_min <= 0.0 && g.y_min <= 0.0 && g.y_max >= 0.0);
    if let Some(fov) = sensor {
        for row in r.y..r.y + r.h {
            for col in r.x..r.x + r.w {
                let (x, y) = view.metres(col, row);
                if !in_fov(x, y, fov) {
                    cv.set(col, row, OUTSIDE_FOV);
                }
            }
        }
    }
    for x in ticks(g.x_min, g.x_max) {
        cv.line(view.px(x, g.y_min), view.px(x, g.y_max), 1, GRID_LINE);
    }
    for y in ticks(g.y_min, g.y_max) {
        cv.line(view.px(g.x_min, y), view.px(g.x_max, y), 1, GRID_LINE);
    }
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
    cv.frame(r.x, r.y, r.w + 1, r.h + 1, 1, EXTENT);
    if let Some(fov) = sensor {
        for sign in [-1.0f32, 1.0] {
            let a = sign * fov.to_radians();
            let (c, s) = (a.cos(), a.sin());
            // The ray from the origin to where it leaves the grid.
            let mut t = if c > 0.0 { g.x_max / c } else { f32::INFINITY };
            if s > 0.0 {
                t = t.min(g.y_max / s);
            } else if s < 0.0 {
                t = t.min(g.y_min / s);
            }
            cv.dashed(view.px(0.0, 0.0), view.px(c * t, s * t), 1, 6, FOV);
        }
    }
    let pr = if thumb { 0 } else { 1 };
    let inside = |x: f32, y: f32| x >= g.x_min && x < g.x_max && y >= g.y_min && y < g.y_max;
    for p in scene.points.iter().filter(|p| inside(p.x, p.y)) {
        let (x, y) = view.px(p.x, p.y);
        cv.rect(x - pr, y - pr, 2 * pr + 1, 2 * pr + 1, velocity_colour(p.v_r));
    }
    let bw = if thumb { 1 } else { 2 };
    for b in scene.ground_truth.iter().filter(|b| inside(b.x, b.y)) {
        let k = corners(b).map(|(x, y)| view.px(x, y));
        for i in 0..4 {
            cv.line(k[i], k[(i + 1) % 4], bw, GT);
        }
    }
    if scene.all_scores {
        for (b, _) in scene.predictions.iter().filter(|(b, s)| *s < scene.min_score && inside(b.x, b.y)) {
            let k = corners(b).map(|(x, y)| view.px(x, y));
            for i in 0..4 {
                cv.dashed(k[i], k[(i + 1) % 4], 1, 3, PRED_LOW);
            }
        }
    }
    for (b, score) in scene.predictions.iter().filter(|(b, s)| *s >= scene.min_score && inside(b.x, b.y)) {
        let k = corners(b).map(|(x, y)| view.px(x, y));
        for i in 0..4 {
            cv.dashed(k[i], k[(i + 1) % 4], bw, if thumb { 2 } else { 4 }, PRED);
        }
        // Heading tick and score.
        let front = view.px(b.x + b.yaw.cos() * b.length / 2.0, b.y + b.yaw.sin() * b.length / 2.0);
        cv.line(view.px(b.x, b.y), front, 1, PRED);
        if !thumb {
            let top = k.iter().map(|p| p.1).min().unwrap_or(0);
            let right = k.iter().map(|p| p.0).max().unwrap_or(0);
            cv.text_box(right + 1, top - 7, &format!("{score:.2}"), 1, PRED, BG, 1);
        }
    }
    if let Some(_fov) = sensor {
        sensor_mark(cv, view.px(0.0, 0.0), if thumb { 4 } else { 7 });
    }
    scale_bar(cv, view, r, if thumb { 1 } else { 2 });
}

/// A black triangle pointing forward (up) with its tip `size` pixels above `at`.
fn sensor_mark(cv: &mut Canvas, at: (i64, i64), size: i64) {
    for dy in 0..=2 * size {
        let half = dy / 2;
        cv.rect(at.0 - half, at.1 - size + dy, 2 * half + 1, 1, INK);
    }
}

/// A 10 m bar with end ticks and its label, on a white box in the plot's lower right.
fn scale_bar(cv: &mut Canvas, view: &View, r: Rect, font: i64) {
    let len = (STEP_M * view.s).round() as i64;
    let label = format!("{} m", STEP_M as i64);
    let (bw, bh) = (len.max(text_width(&label, font)) + 12, text_height(font) + 16);
    let (bx, by) = (r.x + r.w - bw - 6, r.y + r.h - bh - 6);
    cv.rect(bx, by, bw, bh, BG);
    cv.frame(bx, by, bw, bh, 1, EXTENT);
    let (x0, y) = (bx + (bw - len) / 2, by + bh - 6);
    cv.rect(x0, y - 1, len, 3, INK);
    cv.rect(x0, y - 4, 1, 7, INK);
    cv.rect(x0 + len - 1, y - 4, 1, 7, INK);
    cv.text(bx + (bw - text_width(&label, font)) / 2, by + 4, &label, font, INK);
}

/// Ticks and labels in metres on the left (x, forward) and below (y, left positive).
fn draw_axes(cv: &mut Canvas, view: &View) {
    let g = view.grid;
    let r = view.plot();
    for x in ticks(g.x_min, g.x_max) {
        let (_, row) = view.px(x, g.y_max);
        cv.rect(r.x - 6, row, 6, 1, INK);
        let t = format!("{}", x as i64);
        cv.text(r.x - 9 - text_width(&t, 2), row - 5, &t, 2, INK);
    }
    for y in ticks(g.y_min, g.y_max) {
        let (col, _) = view.px(g.x_min, y);
        cv.rect(col, r.y + r.h + 1, 1, 6, INK);
        let t = format!("{}", y as i64);
        cv.text(col - text_width(&t, 2) / 2, r.y + r.h + 10, &t, 2, INK);
    }
    cv.text(r.x - 48, r.y - 16, "x (m) forward", 2, INK);
    let t = "y (m), + left";
    cv.text(r.x + (r.w - text_width(t, 2)) / 2, r.y + r.h + 28, t, 2, INK);
}

/// A horizontal velocity colour bar `w` × `h` at (x, y) with its values below.
fn colour_bar(cv: &mut Canvas, x: i64, y: i64, w: i64, h: i64, font: i64) {
    for i in 0..w {
        let v = -V_MAX + 2.0 * V_MAX * (i as f32 + 0.5) / w as f32;
        cv.rect(x + i, y, 1, h, velocity_colour(v));
    }
    cv.frame(x - 1, y - 1, w + 2, h + 2, 1, INK);
    for (k, label) in ["-5", "0", "+5"].iter().enumerate() {
        let cx = x + (w - 1) * k as i64 / 2;
        cv.rect(cx, y + h + 1, 1, 3, INK);
        cv.text(cx - text_width(label, font) / 2, y + h + 6, label, font, INK);
    }
}

/// The legend's largest height (four anchor scales and faint predictions).
const LEGEND_H: i64 = 480;

/// The legend: symbols and what they mean, and the velocity colour bar; its frame is as
/// tall as its content (at most `r.h`).
fn draw_legend(cv: &mut Canvas, r: Rect, scene: &Scene<'_>) {
    let (x, mut y) = (r.x + 12, r.y + 12);
    cv.text(x, y, "legend", 2, INK);
    y += 24;
    let row = |cv: &mut Canvas, y: &mut i64, text: &str| {
        cv.text(x + 34, *y + 2, text, 2, INK);
        *y += 24;
    };
    let dashed_box = |cv: &mut Canvas, y: i64, width: i64, dash: i64, c: Rgb| {
        let (x1, y1) = (x + 24, y + 13);
        for (a, b) in [((x, y), (x1, y)), ((x, y1), (x1, y1)), ((x, y), (x, y1)), ((x1, y), (x1, y1))] {
            cv.dashed(a, b, width, dash, c);
        }
    };
    cv.frame(x, y, 24, 14, 2, GT);
    row(cv, &mut y, "label (truth)");
    dashed_box(cv, y, 2, 4, PRED);
    row(cv, &mut y, &format!("prediction >= {:.2}", scene.min_score));
    cv.text(x + 34, y - 4, &format!("{} of {} shown", scene.shown(), scene.predictions.len()), 2, INK);
    y += 20;
    if scene.all_scores {
        dashed_box(cv, y, 1, 3, PRED_LOW);
        row(cv, &mut y, &format!("below {:.2}", scene.min_score));
    }
    for (k, c) in ANCHOR.iter().enumerate().take(scene.anchor_scales.min(4)) {
        let s = 1 + k as i64;
        cv.rect(x + 12 - s, y + 7 - s, 2 * s + 1, 2 * s + 1, *c);
        row(cv, &mut y, &format!("anchor, scale {k}"));
    }
    if let Some(fov) = scene.half_fov_deg {
        sensor_mark(cv, (x + 12, y + 7), 7);
        row(cv, &mut y, &format!("radar, fov ±{fov:.0}°"));
        cv.rect(x, y, 24, 14, OUTSIDE_FOV);
        cv.frame(x, y, 24, 14, 1, EXTENT);
        row(cv, &mut y, "outside fov");
    }
    cv.frame(x, y, 24, 14, 1, EXTENT);
    row(cv, &mut y, "grid extent");
    cv.rect(x, y + 6, 24, 1, GRID_LINE);
    cv.rect(x + 12, y, 1, 14, GRID_LINE);
    row(cv, &mut y, &format!("grid lines {} m", STEP_M as i64));
    y += 6;
    cv.text(x, y, "points by radial", 2, INK);
    y += 16;
    cv.text(x, y, "velocity v_r (m/s)", 2, INK);
    y += 20;
    colour_bar(cv, x + 4, y, r.w - 32, 14, 2);
    y += 36;
    cv.text(x + 4, y, "approaching", 2, INK);
    let t = "receding";
    cv.text(r.x + r.w - 28 - text_width(t, 2), y, t, 2, INK);
    y += 22;
    cv.frame(r.x, r.y, r.w, (y - r.y).min(r.h), 1, EXTENT);
}

/// The title line: frame, model file name, threshold.
fn title(scene: &Scene<'_>) -> String {
    let mut t = scene.frame.clone();
    if let Some(m) = &scene.model {
        t.push_str(&format!(" | model {m} | score >= {:.2}", scene.min_score));
        if scene.all_scores {
            t.push_str(" (lower: faint)");
        }
    }
    t
}

/// Draws the full picture (see [`layout`]); an error when it would be over
/// [`crate::canvas::MAX_PIXELS`] (a large grid at a large scale).
pub fn render(scene: &Scene<'_>) -> Result<Canvas, String> {
    let l = layout(&scene.grid, scene.scale);
    let mut cv = Canvas::try_new(l.width, l.height)?;
    let view = View { grid: scene.grid, s: scene.scale, ox: l.plot.x as f32, oy: l.plot.y as f32 };
    draw_plot(&mut cv, &view, scene, false);
    draw_axes(&mut cv, &view);
    draw_legend(&mut cv, l.legend, scene);
    let t = title(scene);
    let font = if text_width(&t, 2) <= l.width as i64 - 16 { 2 } else { 1 };
    cv.text(8, 10, &t, font, INK);
    Ok(cv)
}

/// A small picture of one frame: its id and counts, the plot with the sensor and a scale bar
/// (an error as [`render`]'s).
pub fn render_thumb(scene: &Scene<'_>) -> Result<Canvas, String> {
    let (pw, ph) = plot_size(&scene.grid, scene.scale);
    let mut cv = Canvas::try_new((pw + 12) as usize, (ph + 34) as usize)?;
    let view = View { grid: scene.grid, s: scene.scale, ox: 6.0, oy: 26.0 };
    draw_plot(&mut cv, &view, scene, true);
    // The frame's id alone (the sheet's heading says which dataset).
    let id = scene.frame.split_whitespace().last().unwrap_or("");
    let t = format!("{id}: {} labels, {} predictions", scene.ground_truth.len(), scene.shown());
    cv.text(6, 8, &t, if text_width(&t, 2) <= pw + 8 { 2 } else { 1 }, INK);
    Ok(cv)
}

/// Several frames as thumbnails, `cols` a row, under a title and a one-line legend (an error
/// as [`render`]'s, for the sheet as a whole too).
pub fn contact_sheet(scenes: &[Scene<'_>], cols: usize, heading: &str) -> Result<Canvas, String> {
    let thumbs: Vec<Canvas> = scenes.iter().map(render_thumb).collect::<Result<_, _>>()?;
    let cols = cols.max(1);
    let (tw, th) = thumbs.first().map_or((300, 300), |t| (t.width as i64, t.height as i64));
    let rows = thumbs.len().div_ceil(cols).max(1) as i64;
    let head = 64;
    let width = (cols as i64 * tw).max(560);
    let mut cv = Canvas::try_new(width as usize, (head + rows * th) as usize)?;
    let font = if text_width(heading, 2) <= width - 16 { 2 } else { 1 };
    cv.text(8, 8, heading, font, INK);
    let (mut x, y) = (8, 30);
    cv.frame(x, y, 20, 12, 2, GT);
    cv.text(x + 26, y + 3, "label", 1, INK);
    x += 26 + text_width("label", 1) + 14;
    for (a, b) in
        [((x, y), (x + 20, y)), ((x, y + 11), (x + 20, y + 11)), ((x, y), (x, y + 11)), ((x + 20, y), (x + 20, y + 11))]
    {
        cv.dashed(a, b, 1, 2, PRED);
    }
    let min = scenes.first().map_or(0.0, |s| s.min_score);
    let t = format!("prediction >= {min:.2}");
    cv.text(x + 26, y + 3, &t, 1, INK);
    x += 26 + text_width(&t, 1) + 14;
    sensor_mark(&mut cv, (x + 5, y + 6), 5);
    let t = match scenes.first().and_then(|s| s.half_fov_deg) {
        Some(f) => format!("radar, fov ±{f:.0}° (outside shaded)"),
        None => "radar".to_string(),
    };
    cv.text(x + 16, y + 3, &t, 1, INK);
    x += 16 + text_width(&t, 1) + 14;
    cv.text(x, y + 3, "v_r m/s", 1, INK);
    x += text_width("v_r m/s", 1) + 6;
    colour_bar(&mut cv, x, y, 90, 10, 1);
    x += 90 + 16;
    cv.text(x, y + 3, &format!("grid {} m", STEP_M as i64), 1, INK);
    for (k, t) in thumbs.iter().enumerate() {
        cv.blit(t, (k % cols) as i64 * tw, head + (k / cols) as i64 * th);
    }
    Ok(cv)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene<'a>(pts: &'a [RadarPoint], gt: &'a [DrawBox], pr: &'a [(DrawBox, f32)], all: bool) -> Scene<'a> {
        let grid = Grid { x_min: 0.0, x_max: 16.0, y_min: -8.0, y_max: 8.0, cell: 0.5 };
        Scene {
            grid,
            points: pts,
            ground_truth: gt,
            predictions: pr,
            min_score: 0.5,
            all_scores: all,
            anchor_scales: 2,
            scale: 10.0,
            frame: "test frame 000001".into(),
            model: Some("m.safetensors".into()),
            half_fov_deg: Some(55.0),
        }
    }

    fn count(cv: &Canvas, c: Rgb) -> usize {
        (0..cv.height).flat_map(|y| (0..cv.width).map(move |x| (x, y))).filter(|&(x, y)| cv.get(x, y) == c).count()
    }

    #[test]
    fn draws_points_boxes_extent_and_legend() {
        let pts =
            [RadarPoint { x: 4.0, y: 0.0, v_r: -5.0, rcs: 0.0 }, RadarPoint { x: 10.0, y: 2.0, v_r: 6.0, rcs: 0.0 }];
        let gt = [DrawBox { x: 8.0, y: 0.0, yaw: 0.3, length: 4.0, width: 2.0 }];
        let pr = [(DrawBox { x: 12.0, y: -3.0, yaw: 0.0, length: 4.0, width: 2.0 }, 0.9)];
        let sc = scene(&pts, &gt, &pr, false);
        let cv = render(&sc).unwrap();
        let l = layout(&sc.grid, 10.0);
        assert_eq!((cv.width, cv.height), (l.width, l.height));
        assert!(count(&cv, GT) > 50, "gt box drawn");
        assert!(count(&cv, PRED) > 30, "prediction drawn");
        assert!(count(&cv, EXTENT) > 100, "extent drawn");
        assert!(count(&cv, OUTSIDE_FOV) > 100, "fov shaded");
        assert!(count(&cv, ANCHOR[0]) > 0 && count(&cv, ANCHOR[1]) > 0, "anchors drawn");
        // The approaching point is blue at its pixel.
        let view = View { grid: sc.grid, s: 10.0, ox: l.plot.x as f32, oy: l.plot.y as f32 };
        let (x, y) = view.px(4.0, 0.0);
        assert_eq!(cv.get(x as usize, y as usize), velocity_colour(-5.0));
        // The legend's colour bar holds both ends of the scale.
        let lg = l.legend;
        let legend: Vec<Rgb> = (lg.y..lg.y + lg.h)
            .flat_map(|y| (lg.x..lg.x + lg.w).map(move |x| (x, y)))
            .map(|(x, y)| cv.get(x as usize, y as usize))
            .collect();
        assert!(legend.contains(&velocity_colour(-V_MAX)) && legend.contains(&velocity_colour(V_MAX)));
    }

    #[test]
    fn predictions_below_the_threshold_only_on_request() {
        let pr = [(DrawBox { x: 12.0, y: -3.0, yaw: 0.0, length: 4.0, width: 2.0 }, 0.2)];
        let off = render(&scene(&[], &[], &pr, false)).unwrap();
        assert_eq!(count(&off, PRED_LOW), 0);
        assert!(count(&off, PRED) < 200, "only the legend's swatch");
        let on = render(&scene(&[], &[], &pr, true)).unwrap();
        assert!(count(&on, PRED_LOW) > 20);
    }

    #[test]
    fn metres_and_pixels_agree() {
        let grid = Grid { x_min: 0.0, x_max: 96.0, y_min: -48.0, y_max: 48.0, cell: 0.5 };
        let v = View { grid, s: 8.0, ox: 56.0, oy: 52.0 };
        let (c, r) = v.px(30.0, -10.0);
        let (x, y) = v.metres(c, r);
        assert!((x - 30.0).abs() < 0.2 && (y + 10.0).abs() < 0.2);
        assert!(in_fov(10.0, 0.0, 55.0) && !in_fov(10.0, 20.0, 55.0));
    }

    #[test]
    fn a_picture_over_max_pixels_is_an_error() {
        // A grid of 8192 cells of 10 m a side (allowed by the core) at 4 px/m: 327,680 px a side.
        let mut big = scene(&[], &[], &[], false);
        big.grid = Grid { x_min: 0.0, x_max: 81_920.0, y_min: -40_960.0, y_max: 40_960.0, cell: 10.0 };
        big.scale = 4.0;
        let mut huge = scene(&[], &[], &[], false);
        huge.grid = Grid { x_min: -3e38, x_max: 3e38, y_min: -3e38, y_max: 3e38, cell: 1e35 };
        for s in [big, huge] {
            for e in [render(&s).err(), render_thumb(&s).err(), contact_sheet(&[s], 1, "s").err()] {
                assert!(e.is_some_and(|e| e.contains("MAX_PIXELS")));
            }
        }
    }

    #[test]
    fn contact_sheet_tiles_thumbnails() {
        let scenes: Vec<Scene> = (0..6).map(|_| scene(&[], &[], &[], false)).collect();
        let thumb = render_thumb(&scenes[0]).unwrap();
        let cv = contact_sheet(&scenes, 3, "sheet").unwrap();
        assert_eq!(cv.width, (3 * thumb.width).max(560));
        assert_eq!(cv.height, 64 + 2 * thumb.height);
    }
}
