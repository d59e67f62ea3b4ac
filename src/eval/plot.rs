//! The PR-curve PNG: one panel per class of the report (in the report's order), each with
//! precision over recall for the four thresholds (0.5 m blue, 1 m green, 2 m orange, 4 m red;
//! drawn widest first, so equal curves nest),
//! a light grid every 0.1, the class name and its mAP on top, and one legend line per
//! threshold with its AP. Drawn into an RGB buffer with a built-in 3x5 pixel font.

use std::path::Path;

use super::report::{threshold_key, Report};

use crate::canvas::{encode_png, Canvas, Rgb};

const BLACK: Rgb = [0, 0, 0];
const GRID: Rgb = [225, 225, 225];
/// Colours of the thresholds, in `dist_ths` order (repeating beyond four).
const COLOURS: [Rgb; 4] = [[31, 119, 180], [44, 160, 44], [255, 127, 14], [214, 39, 40]];

const PANEL_W: usize = 300;
const PANEL_H: usize = 370;
const PLOT_X: usize = 34;
const PLOT_Y: usize = 34;
const PLOT_S: usize = 250;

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
