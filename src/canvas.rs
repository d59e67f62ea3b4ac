//! A small RGB raster with lines, rectangles, a 3x5 pixel font (scaled by whole pixels, plain
//! or on a box) and PNG encoding: what the PR-curve plot and the BEV renderer draw with.

/// An RGB colour.
pub type Rgb = [u8; 3];

/// An RGB image.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    /// Row-major RGB bytes.
    pub data: Vec<u8>,
}

/// The largest picture drawn (pixels): 64 Mpx, 192 MiB of RGB. A model's grid sets a BEV
/// picture's size (up to 8192 cells a side, of any cell size), so its size is checked.
pub const MAX_PIXELS: usize = 1 << 26;

impl Canvas {
    /// A white canvas (for the fixed-size pictures: the PR-curve plot).
    pub fn new(width: usize, height: usize) -> Self {
        Canvas { width, height, data: vec![255; width * height * 3] }
    }

    /// A white canvas of a size that comes from input; an error above [`MAX_PIXELS`] or when
    /// its memory cannot be had.
    pub fn try_new(width: usize, height: usize) -> Result<Self, String> {
        let px = width.checked_mul(height).filter(|&p| p <= MAX_PIXELS).ok_or_else(|| {
            format!("a {width} x {height} picture is over MAX_PIXELS ({MAX_PIXELS}): use a smaller --scale")
        })?;
        let mut data = Vec::new();
        data.try_reserve_exact(3 * px).map_err(|_| format!("cannot allocate a {width} x {height} picture"))?;
        data.resize(3 * px, 255);
        Ok(Canvas { width, height, data })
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

    /// A filled rectangle.
    pub fn rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb) {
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

    /// A rectangle's outline, `width` pixels thick, inside (x, y, w, h).
    pub fn frame(&mut self, x: i64, y: i64, w: i64, h: i64, width: i64, c: Rgb) {
        self.rect(x, y, w, width, c);
        self.rect(x, y + h - width, w, width, c);
        self.rect(x, y, width, h, c);
        self.rect(x + w - width, y, width, h, c);
    }

    /// A dashed line: `dash` pixels drawn, `dash` skipped, `width` thick.
    pub fn dashed(&mut self, a: (i64, i64), b: (i64, i64), width: i64, dash: i64, c: Rgb) {
        let (dx, dy) = ((b.0 - a.0) as f32, (b.1 - a.1) as f32);
        let len = (dx * dx + dy * dy).sqrt().max(1.0);
        let steps = (len / dash.max(1) as f32).ceil() as i64;
        for i in (0..steps).step_by(2) {
            let t0 = i as f32 / steps as f32;
            let t1 = ((i + 1) as f32 / steps as f32).min(1.0);
            let p = (a.0 + (dx * t0).round() as i64, a.1 + (dy * t0).round() as i64);
            let q = (a.0 + (dx * t1).round() as i64, a.1 + (dy * t1).round() as i64);
            self.line(p, q, width, c);
        }
    }

    /// Copies `src` with its top-left at (x, y) (clipped).
    pub fn blit(&mut self, src: &Canvas, x: i64, y: i64) {
        for sy in 0..src.height {
            for sx in 0..src.width {
                self.set(x + sx as i64, y + sy as i64, src.get(sx, sy));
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

/// Width in pixels of `s` in the 3x5 font at `scale` (no trailing gap).
pub fn text_width(s: &str, scale: i64) -> i64 {
    (s.chars().count() as i64 * 4 - 1).max(0) * scale
}

/// Height in pixels of one line of the font at `scale`.
pub fn text_height(scale: i64) -> i64 {
    5 * scale
}

impl Canvas {
    /// Text on a filled box with `pad` pixels around it; returns the box's width and height.
    #[allow(clippy::too_many_arguments)]
    pub fn text_box(&mut self, x: i64, y: i64, s: &str, scale: i64, fg: Rgb, bg: Rgb, pad: i64) -> (i64, i64) {
        let (w, h) = (text_width(s, scale) + 2 * pad, text_height(scale) + 2 * pad);
        self.rect(x, y, w, h, bg);
        self.text(x + pad, y + pad, s, scale, fg);
        (w, h)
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
        '+' => [0, 2, 7, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        '>' => [4, 2, 1, 2, 4],
        '<' => [1, 2, 4, 2, 1],
        '|' => [2, 2, 2, 2, 2],
        '/' => [1, 1, 2, 4, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        ',' => [0, 0, 0, 2, 4],
        '%' => [5, 1, 2, 4, 5],
        '#' => [5, 7, 5, 7, 5],
        '\'' => [2, 2, 0, 0, 0],
        '°' => [2, 5, 2, 0, 0],
        '±' => [2, 7, 2, 0, 7],
        _ => [0; 5],
    }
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
