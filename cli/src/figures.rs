//! Pictures the commands write: grey and colour PNGs, and small SVG line plots.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use crate::cmd::{CliError, CmdResult};

/// An 8-bit RGB picture in memory.
#[derive(Clone, Debug)]
pub struct Rgb {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width·height·3` bytes, row-major.
    pub data: Vec<u8>,
}

impl Rgb {
    /// A picture from a grey plane (stride = width).
    pub fn from_gray(gray: &[u8], width: usize, height: usize) -> Self {
        let mut data = Vec::with_capacity(width * height * 3);
        for &g in &gray[..width * height] {
            data.extend_from_slice(&[g, g, g]);
        }
        Rgb {
            width,
            height,
            data,
        }
    }

    /// Two pictures of equal height side by side with a gap.
    pub fn side_by_side(a: &Rgb, b: &Rgb, gap: usize) -> Rgb {
        let height = a.height.max(b.height);
        let width = a.width + gap + b.width;
        let mut out = Rgb {
            width,
            height,
            data: vec![255; width * height * 3],
        };
        out.blit(a, 0, 0);
        out.blit(b, a.width + gap, 0);
        out
    }

    /// Half the size, each pixel the mean of a 2×2 block (for contact sheets).
    pub fn halved(&self) -> Rgb {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut out = Rgb {
            width: w.max(1),
            height: h.max(1),
            data: vec![0; w.max(1) * h.max(1) * 3],
        };
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let at =
                        |xx: usize, yy: usize| u32::from(self.data[(yy * self.width + xx) * 3 + c]);
                    let sum = at(2 * x, 2 * y)
                        + at(2 * x + 1, 2 * y)
                        + at(2 * x, 2 * y + 1)
                        + at(2 * x + 1, 2 * y + 1);
                    out.data[(y * w + x) * 3 + c] = (sum / 4) as u8;
                }
            }
        }
        out
    }

    /// Pictures one below the other, `gap` white pixels apart, left-aligned.
    pub fn stacked(rows: &[Rgb], gap: usize) -> Rgb {
        let w = rows.iter().map(|r| r.width).max().unwrap_or(1);
        let h = rows.iter().map(|r| r.height + gap).sum::<usize>().max(1);
        let mut out = Rgb {
            width: w,
            height: h,
            data: vec![255; w * h * 3],
        };
        let mut y = 0;
        for r in rows {
            out.blit(r, 0, y);
            y += r.height + gap;
        }
        out
    }

    /// Copy `src` with its top-left corner at `(x0, y0)`.
    pub fn blit(&mut self, src: &Rgb, x0: usize, y0: usize) {
        for y in 0..src.height.min(self.height.saturating_sub(y0)) {
            let w = src.width.min(self.width.saturating_sub(x0));
            let d = ((y0 + y) * self.width + x0) * 3;
            let s = y * src.width * 3;
            self.data[d..d + w * 3].copy_from_slice(&src.data[s..s + w * 3]);
        }
    }

    /// Set one pixel, ignoring points outside.
    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A filled square of side `2r+1` around `(x, y)`.
    pub fn dot(&mut self, x: f32, y: f32, r: i64, c: [u8; 3]) {
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        for dy in -r..=r {
            for dx in -r..=r {
                self.put(cx + dx, cy + dy, c);
            }
        }
    }

    /// A straight line.
    pub fn line(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, c: [u8; 3]) {
        let n = (x1 - x0).abs().max((y1 - y0).abs()).ceil().clamp(1.0, 1e5) as i64;
        for k in 0..=n {
            let t = k as f32 / n as f32;
            self.put(
                (x0 + t * (x1 - x0)).round() as i64,
                (y0 + t * (y1 - y0)).round() as i64,
                c,
            );
        }
    }

    /// Write as PNG.
    pub fn write_png(&self, path: &Path) -> CmdResult {
        write_png(
            path,
            &self.data,
            self.width,
            self.height,
            png::ColorType::Rgb,
        )
    }
}

fn write_png(path: &Path, data: &[u8], w: usize, h: usize, color: png::ColorType) -> CmdResult {
    let err = |e: &dyn std::fmt::Display| CliError(format!("cannot write {}: {e}", path.display()));
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| err(&e))?;
        }
    }
    let file = File::create(path).map_err(|e| err(&e))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), w as u32, h as u32);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| err(&e))?;
    writer.write_image_data(data).map_err(|e| err(&e))?;
    writer.finish().map_err(|e| err(&e))?;
    Ok(())
}

/// A picture of a CNS image (two bytes per pixel, x then y): hue = gradient direction
/// (0° = right = red, 90° = down, …), brightness = |cns| (1 = full).
pub fn cns_picture(cns: &[u8], width: usize, height: usize) -> Rgb {
    let mut data = Vec::with_capacity(width * height * 3);
    for px in cns[..2 * width * height].chunks_exact(2) {
        let (x, y) = (
            (px[0] as f32 - 128.0) / 128.0,
            (px[1] as f32 - 128.0) / 128.0,
        );
        let value = (x * x + y * y).sqrt().min(1.0);
        let hue = y.atan2(x).rem_euclid(std::f32::consts::TAU) / std::f32::consts::TAU * 6.0;
        data.extend_from_slice(&hsv_to_rgb(hue, value));
    }
    Rgb {
        width,
        height,
        data,
    }
}

/// Fully saturated colour of hue `h` ∈ [0, 6) (sextants) and brightness `v` ∈ [0, 1].
fn hsv_to_rgb(h: f32, v: f32) -> [u8; 3] {
    let f = h - h.floor();
    let (p, q, t) = (0.0, v * (1.0 - f), v * f);
    let (r, g, b) = match h as u32 % 6 {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    let c = |x: f32| (x * 255.0).round().clamp(0.0, 255.0) as u8;
    [c(r), c(g), c(b)]
}

/// A named series of `(x, y)` points for [`line_plot_svg`].
pub struct Series<'a> {
    /// Legend text.
    pub name: &'a str,
    /// CSS colour.
    pub color: &'a str,
    /// The points.
    pub points: Vec<(f64, f64)>,
}

/// The plot area of an SVG figure: size, margins and the data ranges its axes span.
struct PlotFrame {
    w: f64,
    h: f64,
    ml: f64,
    mr: f64,
    mt: f64,
    mb: f64,
    x: (f64, f64),
    y: (f64, f64),
}

impl PlotFrame {
    fn px(&self, x: f64) -> f64 {
        self.ml + (x - self.x.0) / (self.x.1 - self.x.0) * (self.w - self.ml - self.mr)
    }

    fn py(&self, y: f64) -> f64 {
        self.h - self.mb - (y - self.y.0) / (self.y.1 - self.y.0) * (self.h - self.mt - self.mb)
    }

    /// The `<svg>` opening, white background and title.
    fn header(&self, title: &str) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{}\" y=\"22\" font-size=\"15\">{}</text>\n",
            self.w,
            self.h,
            self.ml,
            xml(title)
        )
    }

    /// Both axes with six ticks each (y labels by `y_tick`) and the axis labels.
    fn axes(&self, x_label: &str, y_label: &str, y_tick: impl Fn(f64) -> String) -> String {
        let (w, h, ml, mr, mt, mb) = (self.w, self.h, self.ml, self.mr, self.mt, self.mb);
        let mut s = format!(
            "<line x1=\"{ml}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"black\"/>\n<line x1=\"{ml}\" y1=\"{mt}\" x2=\"{ml}\" y2=\"{}\" stroke=\"black\"/>\n",
            h - mb,
            w - mr,
            h - mb,
            h - mb
        );
        for k in 0..=5 {
            let xv = self.x.0 + (self.x.1 - self.x.0) * k as f64 / 5.0;
            let yv = self.y.0 + (self.y.1 - self.y.0) * k as f64 / 5.0;
            s += &format!(
                "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>\n",
                self.px(xv),
                h - mb + 16.0,
                tick(xv),
                ml - 6.0,
                self.py(yv) + 4.0,
                y_tick(yv)
            );
        }
        s += &format!(
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n<text x=\"16\" y=\"{:.1}\" transform=\"rotate(-90 16 {:.1})\" text-anchor=\"middle\">{}</text>\n",
            (ml + w - mr) / 2.0,
            h - 12.0,
            xml(x_label),
            (mt + h - mb) / 2.0,
            (mt + h - mb) / 2.0,
            xml(y_label)
        );
        s
    }
}

/// A simple SVG line plot with axes, ticks and a legend.
pub fn line_plot_svg(title: &str, x_label: &str, y_label: &str, series: &[Series<'_>]) -> String {
    let pts = series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if (x1 - x0).abs() < 1e-12 {
        x1 = x0 + 1.0;
    }
    if (y1 - y0).abs() < 1e-12 {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let f = PlotFrame {
        w: 720.0,
        h: 420.0,
        ml: 70.0,
        mr: 160.0,
        mt: 40.0,
        mb: 50.0,
        x: (x0, x1),
        y: (y0 - pad, y1 + pad),
    };
    let mut s = f.header(title);
    s += &f.axes(x_label, y_label, tick);
    for (i, ser) in series.iter().enumerate() {
        let path: Vec<String> = ser
            .points
            .iter()
            .map(|&(x, y)| format!("{:.1},{:.1}", f.px(x), f.py(y)))
            .collect();
        s += &format!(
            "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"1.5\" points=\"{}\"/>\n",
            ser.color,
            path.join(" ")
        );
        let ly = f.mt + 18.0 * i as f64;
        s += &format!(
            "<line x1=\"{}\" y1=\"{ly}\" x2=\"{}\" y2=\"{ly}\" stroke=\"{}\" stroke-width=\"3\"/><text x=\"{}\" y=\"{}\">{}</text>\n",
            f.w - f.mr + 10.0,
            f.w - f.mr + 30.0,
            ser.color,
            f.w - f.mr + 35.0,
            ly + 4.0,
            xml(ser.name)
        );
    }
    s += "</svg>\n";
    s
}

/// An SVG histogram of `values` in bins `bin` wide (aligned to multiples of `bin`), with the
/// mean and ±1 standard deviation marked (the paper's Fig. 13). No values: empty axes.
///
/// ```
/// let svg = grab_cli::figures::histogram_svg("t", "s", "n", &[1.0, 1.2, 2.6], 0.5);
/// assert!(svg.starts_with("<svg") && svg.matches("<rect").count() == 1 + 2);
/// ```
pub fn histogram_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    values: &[f64],
    bin: f64,
) -> String {
    let bin = if bin.is_finite() && bin > 0.0 {
        bin
    } else {
        1.0
    };
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    let lo = finite.iter().copied().fold(f64::MAX, f64::min);
    let hi = finite.iter().copied().fold(f64::MIN, f64::max);
    let (b0, nb) = if finite.is_empty() {
        (0.0, 1usize)
    } else {
        let b0 = (lo / bin).floor();
        (b0 * bin, ((hi / bin).floor() - b0) as usize + 1)
    };
    let mut counts = vec![0usize; nb];
    for v in &finite {
        let i = (((v - b0) / bin).floor() as usize).min(nb - 1);
        counts[i] += 1;
    }
    let cmax = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let f = PlotFrame {
        w: 720.0,
        h: 420.0,
        ml: 70.0,
        mr: 40.0,
        mt: 40.0,
        mb: 50.0,
        x: (b0, b0 + nb as f64 * bin),
        y: (0.0, cmax),
    };
    let mut s = f.header(title);
    for (i, &c) in counts.iter().enumerate() {
        if c == 0 {
            continue;
        }
        let (xa, xb) = (f.px(b0 + i as f64 * bin), f.px(b0 + (i + 1) as f64 * bin));
        s += &format!(
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#7aa6d6\" stroke=\"#2b5d8f\"/>\n",
            xa,
            f.py(c as f64),
            (xb - xa).max(1.0),
            f.py(0.0) - f.py(c as f64)
        );
    }
    s += &f.axes(x_label, y_label, |c| format!("{c:.0}"));
    if !finite.is_empty() {
        let mean = finite.iter().sum::<f64>() / finite.len() as f64;
        let sd =
            (finite.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / finite.len() as f64).sqrt();
        for (x, dash, label) in [
            (mean, "", format!("mean {mean:.2}")),
            (mean - sd, " stroke-dasharray=\"4 3\"", String::new()),
            (
                mean + sd,
                " stroke-dasharray=\"4 3\"",
                format!("±1 sd {sd:.2}"),
            ),
        ] {
            s += &format!(
                "<line x1=\"{0:.1}\" y1=\"{1}\" x2=\"{0:.1}\" y2=\"{2}\" stroke=\"#d62728\"{dash}/>\n<text x=\"{3:.1}\" y=\"{4}\" fill=\"#d62728\">{5}</text>\n",
                f.px(x),
                f.mt,
                f.h - f.mb,
                f.px(x) + 4.0,
                f.mt + 14.0,
                xml(&label)
            );
        }
    }
    s += "</svg>\n";
    s
}

fn tick(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Escape text for XML.
pub fn xml(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Write a text file, creating its folder.
pub fn write_text(path: &Path, text: &str) -> CmdResult {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .map_err(|e| CliError(format!("cannot create {}: {e}", dir.display())))?;
        }
    }
    std::fs::write(path, text)
        .map_err(|e| CliError(format!("cannot write {}: {e}", path.display())))
}

/// Draw contour points: a dot at each point and a short tick along its normal.
pub fn draw_contour(
    img: &mut Rgb,
    points: &[grab_core::vision::contour::ContourPoint],
    x0: f32,
    color: [u8; 3],
) {
    let s = 5.0 / grab_core::vision::contour::NORMAL_SCALE as f32;
    for p in points {
        let (x, y) = (p.x as f32 + x0, p.y as f32);
        img.line(x, y, x + p.nx as f32 * s, y + p.ny as f32 * s, color);
        img.dot(x, y, 1, color);
    }
}

/// One shape of a [`Plot2d`], in plot coordinates (metres; `u` to the right, `v` up).
#[derive(Clone, Debug)]
pub enum Shape {
    /// A dot of `r` pixels.
    Dot {
        /// Centre.
        at: (f32, f32),
        /// Radius, pixels.
        r: f32,
        /// Colour.
        color: [u8; 3],
    },
    /// A line `width` pixels wide.
    Line {
        /// Start.
        a: (f32, f32),
        /// End.
        b: (f32, f32),
        /// Width, pixels.
        width: f32,
        /// Colour.
        color: [u8; 3],
    },
    /// A circle of radius `r` metres, filled (lightly) or not.
    Circle {
        /// Centre.
        at: (f32, f32),
        /// Radius, metres.
        r: f32,
        /// Colour.
        color: [u8; 3],
        /// Filled with a light tint.
        fill: bool,
    },
    /// A polyline.
    Polyline {
        /// The points.
        points: Vec<(f32, f32)>,
        /// Width, pixels.
        width: f32,
        /// Colour.
        color: [u8; 3],
    },
}

/// A 2-D plot with equal scales on both axes (a top view, a map): shapes, a title, a legend and a
/// scale bar; drawn as SVG or PNG.
#[derive(Clone, Debug)]
pub struct Plot2d {
    /// Title.
    pub title: String,
    /// Plot range along `u`, metres.
    pub u_range: (f32, f32),
    /// Plot range along `v`, metres.
    pub v_range: (f32, f32),
    /// Pixels per metre.
    pub scale: f32,
    /// The shapes, drawn in order.
    pub shapes: Vec<Shape>,
    /// Legend entries.
    pub legend: Vec<(String, [u8; 3])>,
    /// Axis names (`u`, `v`).
    pub axes: (String, String),
}

const PLOT_MARGIN: f32 = 40.0;
const PLOT_LEGEND: f32 = 220.0;

impl Plot2d {
    fn size(&self) -> (f32, f32) {
        let w = (self.u_range.1 - self.u_range.0) * self.scale + 2.0 * PLOT_MARGIN + PLOT_LEGEND;
        let h = (self.v_range.1 - self.v_range.0) * self.scale + 2.0 * PLOT_MARGIN;
        (w.ceil(), h.ceil())
    }

    fn px(&self, (u, v): (f32, f32)) -> (f32, f32) {
        (
            PLOT_MARGIN + (u - self.u_range.0) * self.scale,
            PLOT_MARGIN + (self.v_range.1 - v) * self.scale,
        )
    }

    /// As SVG text.
    pub fn to_svg(&self) -> String {
        let (w, h) = self.size();
        let css = |c: [u8; 3]| format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2]);
        let mut s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{PLOT_MARGIN}\" y=\"22\" font-size=\"15\">{}</text>\n",
            xml(&self.title)
        );
        let (x0, y0) = self.px((self.u_range.0, self.v_range.0));
        let (x1, y1) = self.px((self.u_range.1, self.v_range.1));
        s += &format!(
            "<rect x=\"{x0:.1}\" y=\"{y1:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"#999\"/>\n",
            x1 - x0,
            y0 - y1
        );
        for shape in &self.shapes {
            match shape {
                Shape::Dot { at, r, color } => {
                    let (x, y) = self.px(*at);
                    s += &format!(
                        "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"{r}\" fill=\"{}\"/>\n",
                        css(*color)
                    );
                }
                Shape::Line { a, b, width, color } => {
                    let (xa, ya) = self.px(*a);
                    let (xb, yb) = self.px(*b);
                    s += &format!(
                        "<line x1=\"{xa:.1}\" y1=\"{ya:.1}\" x2=\"{xb:.1}\" y2=\"{yb:.1}\" stroke=\"{}\" stroke-width=\"{width}\"/>\n",
                        css(*color)
                    );
                }
                Shape::Circle { at, r, color, fill } => {
                    let (x, y) = self.px(*at);
                    let fill = if *fill {
                        format!("{}\" fill-opacity=\"0.25", css(*color))
                    } else {
                        "none".to_string()
                    };
                    s += &format!(
                        "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"{:.1}\" fill=\"{fill}\" stroke=\"{}\" stroke-width=\"1.5\"/>\n",
                        r * self.scale,
                        css(*color)
                    );
                }
                Shape::Polyline {
                    points,
                    width,
                    color,
                } => {
                    let pts: Vec<String> = points
                        .iter()
                        .map(|p| {
                            let (x, y) = self.px(*p);
                            format!("{x:.1},{y:.1}")
                        })
                        .collect();
                    s += &format!(
                        "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"{width}\" points=\"{}\"/>\n",
                        css(*color),
                        pts.join(" ")
                    );
                }
            }
        }
        // Scale bar (5 cm) and axis names.
        let bar = 0.05 * self.scale;
        s += &format!(
            "<line x1=\"{x0:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"black\" stroke-width=\"2\"/><text x=\"{:.1}\" y=\"{:.1}\">5 cm</text>\n",
            y0 + 18.0,
            x0 + bar,
            y0 + 18.0,
            x0 + bar + 6.0,
            y0 + 22.0
        );
        s += &format!(
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{} →</text><text x=\"{:.1}\" y=\"{:.1}\">↑ {}</text>\n",
            x1,
            y0 + 22.0,
            xml(&self.axes.0),
            x0 + 4.0,
            y1 + 14.0,
            xml(&self.axes.1)
        );
        for (i, (name, color)) in self.legend.iter().enumerate() {
            let ly = PLOT_MARGIN + 10.0 + 18.0 * i as f32;
            let lx = x1 + 16.0;
            s += &format!(
                "<line x1=\"{lx}\" y1=\"{ly}\" x2=\"{}\" y2=\"{ly}\" stroke=\"{}\" stroke-width=\"4\"/><text x=\"{}\" y=\"{}\">{}</text>\n",
                lx + 20.0,
                css(*color),
                lx + 26.0,
                ly + 4.0,
                xml(name)
            );
        }
        s += "</svg>\n";
        s
    }

    /// As an RGB picture (no text: title and legend are only in the SVG).
    pub fn to_rgb(&self) -> Rgb {
        let (w, h) = self.size();
        let (w, h) = (w as usize, h as usize);
        let mut img = Rgb {
            width: w,
            height: h,
            data: vec![255; w * h * 3],
        };
        let thick = |img: &mut Rgb, a: (f32, f32), b: (f32, f32), width: f32, c: [u8; 3]| {
            let r = ((width - 1.0) / 2.0).round().max(0.0) as i64;
            for dy in -r..=r {
                for dx in -r..=r {
                    img.line(
                        a.0 + dx as f32,
                        a.1 + dy as f32,
                        b.0 + dx as f32,
                        b.1 + dy as f32,
                        c,
                    );
                }
            }
        };
        let (x0, y0) = self.px((self.u_range.0, self.v_range.0));
        let (x1, y1) = self.px((self.u_range.1, self.v_range.1));
        let grey = [150, 150, 150];
        img.line(x0, y0, x1, y0, grey);
        img.line(x0, y1, x1, y1, grey);
        img.line(x0, y0, x0, y1, grey);
        img.line(x1, y0, x1, y1, grey);
        for shape in &self.shapes {
            match shape {
                Shape::Dot { at, r, color } => {
                    let (x, y) = self.px(*at);
                    img.dot(x, y, r.round().max(0.0) as i64, *color);
                }
                Shape::Line { a, b, width, color } => {
                    thick(&mut img, self.px(*a), self.px(*b), *width, *color)
                }
                Shape::Circle { at, r, color, .. } => {
                    let n = 64;
                    for k in 0..n {
                        let t0 = k as f32 / n as f32 * std::f32::consts::TAU;
                        let t1 = (k + 1) as f32 / n as f32 * std::f32::consts::TAU;
                        let p0 = self.px((at.0 + r * t0.cos(), at.1 + r * t0.sin()));
                        let p1 = self.px((at.0 + r * t1.cos(), at.1 + r * t1.sin()));
                        thick(&mut img, p0, p1, 2.0, *color);
                    }
                }
                Shape::Polyline {
                    points,
                    width,
                    color,
                } => {
                    for p in points.windows(2) {
                        thick(&mut img, self.px(p[0]), self.px(p[1]), *width, *color);
                    }
                }
            }
        }
        let bar = 0.05 * self.scale;
        thick(
            &mut img,
            (x0, y0 + 18.0),
            (x0 + bar, y0 + 18.0),
            2.0,
            [0, 0, 0],
        );
        for (i, (_, color)) in self.legend.iter().enumerate() {
            let ly = PLOT_MARGIN + 10.0 + 18.0 * i as f32;
            thick(&mut img, (x1 + 16.0, ly), (x1 + 36.0, ly), 4.0, *color);
        }
        img
    }

    /// Write as `.svg` or `.png`, by the file's extension.
    pub fn write(&self, path: &Path) -> CmdResult {
        match path.extension().and_then(|e| e.to_str()) {
            Some("svg") => write_text(path, &self.to_svg()),
            Some("png") => self.to_rgb().write_png(path),
            _ => Err(CliError(format!(
                "{}: the figure must end in .svg or .png",
                path.display()
            ))),
        }
    }
}
