//! The PR-curve PNG: one panel per class of the report (in the report's order), each with
//! precision over recall for the four thresholds (0.5 m blue, 1 m green, 2 m orange, 4 m red;
//! drawn widest first, so equal curves nest),
//! a light grid every 0.1, the class name and its mAP on top, and one legend line per
//! threshold with its AP. Drawn into an RGB buffer with a built-in 3x5 pixel font.

use std::path::Path;

use super::report::{threshold_key, Report};

type Rgb = [u8; 3];

const BLACK: Rgb = [0, 0, 0];
const GRID: Rgb = [225, 225, 225];
/// Colours of the thresholds, in `dist_ths` order (repeating beyond four).
const COLOURS: [Rgb; 4] = [[31, 119, 180], [44, 160, 44], [255, 127, 14], [214, 39, 40]];

const PANEL_W: usize = 300;
const PANEL_H: usize = 370;
const PLOT_X: usize = 34;
const PLOT_Y: usize = 34;
const PLOT_S: usize = 250;

/// An RGB image.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    /// Row-major RGB bytes.
    pub data: Vec<u8>,
}

impl Canvas {
    /// A white canvas.
    pub fn new(width: usize, height: usize) -> Self {
        Canvas { width, height, data: vec![255; width * height * 3] }
    }

    /// Sets a pixel (ignored outside the canvas).
    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }

    /// The pixel at (x, y).
    pub fn get(&self, x: usize, y: usize) -> Rgb {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    fn rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx, yy, c);
            }
        }
    }

    /// A line `width` pixels thick (Bresenham, square pen).
    pub fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), width: i64, c: Rgb) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            self.rect(x - width / 2, y - width / 2, width, width, c);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// Text in the 3x5 font, `scale` pixels per font pixel, top-left at (x, y).
    pub fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: Rgb) {
        for (k, ch) in s.chars().enumerate() {
            let rows = glyph(ch);
            let gx = x + k as i64 * 4 * scale;
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        self.rect(gx + col * scale, y + r as i64 * scale, scale, scale, c);
                    }
                }
            }
        }
    }
}

/// 3x5 glyphs, one row per byte, bit 2 = left column. Letters are drawn in one case.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_lowercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'a' => [2, 5, 7, 5, 5],
        'b' => [6, 5, 6, 5, 6],
        'c' => [3, 4, 4, 4, 3],
        'd' => [6, 5, 5, 5, 6],
        'e' => [7, 4, 6, 4, 7],
        'f' => [7, 4, 6, 4, 4],
        'g' => [3, 4, 5, 5, 3],
        'h' => [5, 5, 7, 5, 5],
        'i' => [7, 2, 2, 2, 7],
        'j' => [1, 1, 1, 5, 2],
        'k' => [5, 5, 6, 5, 5],
        'l' => [4, 4, 4, 4, 7],
        'm' => [5, 7, 7, 5, 5],
        'n' => [6, 5, 5, 5, 5],
        'o' => [2, 5, 5, 5, 2],
        'p' => [6, 5, 6, 4, 4],
        'q' => [2, 5, 5, 6, 3],
        'r' => [6, 5, 6, 5, 5],
        's' => [3, 4, 2, 1, 6],
        't' => [7, 2, 2, 2, 2],
        'u' => [5, 5, 5, 5, 7],
        'v' => [5, 5, 5, 5, 2],
        'w' => [5, 5, 7, 7, 5],
        'x' => [5, 5, 2, 5, 5],
        'y' => [5, 5, 2, 2, 2],
        'z' => [7, 1, 2, 4, 7],
        '_' => [0, 0, 0, 0, 7],
        '.' => [0, 0, 0, 0, 2],
        ':' => [0, 2, 0, 2, 0],
        '-' => [0, 0, 7, 0, 0],
        _ => [0; 5],
    }
}

/// Draws the report's PR curves.
pub fn render(report: &Report) -> Canvas {
    let names: Vec<&String> = report.classes.keys().collect();
    let n = names.len().max(1);
    let cols = n.min(4);
    let rows = n.div_ceil(cols);
    let mut cv = Canvas::new(cols * PANEL_W, rows * PANEL_H);
    if names.is_empty() {
        cv.text(20, 20, "no classes", 2, BLACK);
        return cv;
    }
    for (k, name) in names.iter().enumerate() {
        let ox = ((k % cols) * PANEL_W) as i64;
        let oy = ((k / cols) * PANEL_H) as i64;
        let class = &report.classes[*name];
        let (px, py, s) = (ox + PLOT_X as i64, oy + PLOT_Y as i64, PLOT_S as i64);
        // Grid every 0.1, then the axes box.
        for i in 1..10 {
            let t = s * i / 10;
            cv.line((px + t, py), (px + t, py + s), 1, GRID);
            cv.line((px, py + t), (px + s, py + t), 1, GRID);
        }
        cv.line((px, py), (px + s, py), 1, BLACK);
        cv.line((px, py + s), (px + s, py + s), 1, BLACK);
        cv.line((px, py), (px, py + s), 1, BLACK);
        cv.line((px + s, py), (px + s, py + s), 1, BLACK);
        cv.text(px - 6, py + s + 4, "0", 1, BLACK);
        cv.text(px + s - 2, py + s + 4, "1", 1, BLACK);
        cv.text(px - 8, py - 2, "1", 1, BLACK);
        cv.text(px + s / 2 - 12, py + s + 4, "recall", 1, BLACK);
        cv.text(px - 28, py + s / 2 - 2, "prec", 1, BLACK);
        cv.text(ox + 10, oy + 10, &format!("{name} map {:.3}", class.map), 2, BLACK);
        // One polyline per threshold, the largest threshold first and widest, so that equal
        // curves show as nested bands.
        for (i, &th) in report.dist_ths.iter().enumerate().rev() {
            let colour = COLOURS[i % COLOURS.len()];
            let key = threshold_key(th);
            let width = 2 + 2 * i as i64;
            if let Some(curve) = class.curves.get(&key) {
                let to_px = |r: f64, p: f64| {
                    let x = px + (r.clamp(0.0, 1.0) * s as f64).round() as i64;
                    let y = py + s - (p.clamp(0.0, 1.0) * s as f64).round() as i64;
                    (x, y)
                };
                for w in 0..curve.recall.len().saturating_sub(1) {
                    let a = to_px(curve.recall[w], curve.precision[w]);
                    let b = to_px(curve.recall[w + 1], curve.precision[w + 1]);
                    cv.line(a, b, width, colour);
                }
            }
            let ly = oy + (PLOT_Y + PLOT_S) as i64 + 20 + i as i64 * 16;
            cv.rect(px, ly + 1, 14, 8, colour);
            let ap = class.ap.get(&key).copied().unwrap_or(0.0);
            cv.text(px + 22, ly, &format!("{key} m ap {ap:.3}"), 2, BLACK);
        }
        // Panel separator.
        cv.line((ox + PANEL_W as i64 - 1, oy), (ox + PANEL_W as i64 - 1, oy + PANEL_H as i64 - 1), 1, GRID);
        cv.line((ox, oy + PANEL_H as i64 - 1), (ox + PANEL_W as i64 - 1, oy + PANEL_H as i64 - 1), 1, GRID);
    }
    cv
}

/// Encodes a canvas as PNG bytes.
pub fn encode_png(cv: &Canvas) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, cv.width as u32, cv.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| format!("png: {e}"))?;
        w.write_image_data(&cv.data).map_err(|e| format!("png: {e}"))?;
    }
    Ok(out)
}

/// Renders the report's PR curves and writes them as a PNG file.
pub fn write_png(report: &Report, path: &Path) -> Result<(), String> {
    let bytes = encode_png(&render(report))?;
    std::fs::write(path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{evaluate, DetectionBox, Submission};

    #[test]
    fn draws_curves_in_threshold_colours() {
        let mut gt = Submission::default();
        gt.add_boxes("s", (0..4).map(|i| DetectionBox::new("s", [i as f64 * 10.0, 0.0, 0.0], "car", -1.0)).collect());
        let mut pred = Submission::default();
        pred.add_boxes(
            "s",
            (0..4).map(|i| DetectionBox::new("s", [i as f64 * 10.0 + 0.7, 0.0, 0.0], "car", 0.9)).collect(),
        );
        let r = evaluate(&gt, &pred, true);
        let cv = render(&r);
        assert_eq!((cv.width, cv.height), (PANEL_W, PANEL_H));
        let count = |c: Rgb| {
            (0..cv.height).flat_map(|y| (0..cv.width).map(move |x| (x, y))).filter(|&(x, y)| cv.get(x, y) == c).count()
        };
        // 0.5 m: no match (a flat line at 0); 1, 2, 4 m: precision 1 everywhere.
        for c in COLOURS {
            assert!(count(c) > 100, "colour {c:?}");
        }
        let bytes = encode_png(&cv).unwrap();
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let reader = dec.read_info().unwrap();
        assert_eq!(reader.info().width as usize, PANEL_W);
    }

    #[test]
    fn empty_report_still_renders() {
        let r = evaluate(&Submission::default(), &Submission::default(), false);
        let cv = render(&r);
        assert!(cv.width > 0 && cv.height > 0);
        assert!(encode_png(&cv).is_ok());
    }
}
