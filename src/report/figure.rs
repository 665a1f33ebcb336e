//! The report's figures as grouped bar charts: the paper's (mean manual switches per trial, one
//! bar per method, error bars of one sd, one panel per task) and the preferences. One layout of plain shapes is drawn both as SVG and as PNG, so the two
//! files show the same picture; the PNG needs a TrueType font for its text.

use super::table::StudyTable;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    pub fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
}

const WHITE: Rgb = Rgb(255, 255, 255);
const INK: Rgb = Rgb(34, 34, 34);
const GRID: Rgb = Rgb(220, 220, 220);

/// Okabe–Ito colours (distinguishable with colour-blindness), by method in table order.
pub const PALETTE: &[Rgb] = &[
    Rgb(0x00, 0x72, 0xb2),
    Rgb(0xe6, 0x9f, 0x00),
    Rgb(0x00, 0x9e, 0x73),
    Rgb(0xcc, 0x79, 0xa7),
    Rgb(0x56, 0xb4, 0xe9),
    Rgb(0xd5, 0x5e, 0x00),
    Rgb(0xf0, 0xe4, 0x42),
    Rgb(0x66, 0x66, 0x66),
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    Start,
    Middle,
    End,
}

/// What a shape stands for; SVG writes it as the element's class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Background,
    Bar,
    ErrorBar,
    Axis,
    Grid,
    LegendSwatch,
    Label,
}

impl Role {
    fn class(self) -> &'static str {
        match self {
            Role::Background => "background",
            Role::Bar => "bar",
            Role::ErrorBar => "error-bar",
            Role::Axis => "axis",
            Role::Grid => "grid",
            Role::LegendSwatch => "legend-swatch",
            Role::Label => "label",
        }
    }
}

/// A shape of the figure, in pixels from the top left. Lines are horizontal or vertical only
/// (all the figure needs), which keeps the PNG rasteriser exact.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Rect {
        x: f64,
        y: f64,
        w: f64,
        h: f64,
        fill: Rgb,
        role: Role,
        /// Tooltip in the SVG, e.g. "water-pouring · lams · trial 1: 7.50 ± 1.20 (n 10)".
        title: Option<String>,
    },
    Line {
        x1: f64,
        y1: f64,
        x2: f64,
        y2: f64,
        width: f64,
        color: Rgb,
        role: Role,
    },
    /// `y` is the baseline.
    Text {
        x: f64,
        y: f64,
        size: f64,
        anchor: Anchor,
        color: Rgb,
        text: String,
    },
}

/// A laid-out figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    pub width: u32,
    pub height: u32,
    pub shapes: Vec<Shape>,
}

/// Smallest and largest figure side in pixels.
pub const SIZE_RANGE: std::ops::RangeInclusive<u32> = 200..=4000;

/// A "nice" tick step (1, 2 or 5 × 10^k) for about `ticks` intervals up to `max`.
fn tick_step(max: f64, ticks: f64) -> f64 {
    let raw = (max / ticks).max(f64::MIN_POSITIVE);
    let power = 10f64.powf(raw.log10().floor());
    let unit = raw / power;
    let nice = if unit <= 1.0 {
        1.0
    } else if unit <= 2.0 {
        2.0
    } else if unit <= 5.0 {
        5.0
    } else {
        10.0
    };
    (nice * power).max(0.5)
}

/// A rough text width for layout when no font is at hand (SVG viewers render their own).
fn estimate_width(text: &str, size: f64) -> f64 {
    text.chars().count() as f64 * size * 0.6
}

fn number_label(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        format!("{v:.1}")
    }
}

/// One bar of a [`BarChart`].
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    /// Index into [`BarChart::series`]: the bar's colour and legend entry.
    pub series: usize,
    pub value: f64,
    /// Half the error bar's length (one sd, say), if any.
    pub error: Option<f64>,
    /// Tooltip in the SVG.
    pub title: String,
}

/// Bars side by side under one label (a trial, a question).
#[derive(Debug, Clone, PartialEq)]
pub struct BarGroup {
    pub label: String,
    /// At most one bar per series; a series without a bar leaves its slot empty.
    pub bars: Vec<Bar>,
}

/// One panel (a task) of a [`BarChart`].
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub title: String,
    pub groups: Vec<BarGroup>,
}

/// A grouped bar chart: the layout of every figure the report draws.
#[derive(Debug, Clone, PartialEq)]
pub struct BarChart {
    /// The legend, in colour order.
    pub series: Vec<String>,
    pub panels: Vec<Panel>,
    /// Written above each panel's y axis.
    pub y_label: String,
    /// The top of the y scale; `None` fits the tallest bar and its error bar.
    pub y_max: Option<f64>,
    /// Shown instead of the panels when there are none.
    pub empty: String,
}

/// Lays out the figure for `table` at `width` × `height` pixels (clamped to [`SIZE_RANGE`]).
pub fn layout_figure(table: &StudyTable, width: u32, height: u32) -> Figure {
    let methods = table.methods();
    let panels = table
        .tasks()
        .iter()
        .map(|task| Panel {
            title: task.to_string(),
            groups: table
                .trials(task)
                .iter()
                .map(|trial| BarGroup {
                    label: format!("trial {trial}"),
                    bars: methods
                        .iter()
                        .enumerate()
                        .filter_map(|(series, method)| {
                            let s = &table.row(task, method, *trial)?.manual_switches;
                            Some(Bar {
                                series,
                                value: s.mean,
                                error: s.sd,
                                title: format!(
                                    "{task} · {method} · trial {trial}: {:.2}{} (n {})",
                                    s.mean,
                                    s.sd.map(|sd| format!(" ± {sd:.2}")).unwrap_or_default(),
                                    s.n
                                ),
                            })
                        })
                        .collect(),
                })
                .collect(),
        })
        .collect();
    layout_bars(
        &BarChart {
            series: methods.iter().map(|m| m.to_string()).collect(),
            panels,
            y_label: "manual switches".into(),
            y_max: None,
            empty: "no trials".into(),
        },
        width,
        height,
    )
}

/// Lays out `chart` at `width` × `height` pixels (clamped to [`SIZE_RANGE`]): the legend across
/// the top, one panel per task side by side with one y scale, bars no wider than 60 px.
pub fn layout_bars(chart: &BarChart, width: u32, height: u32) -> Figure {
    let width = width.clamp(*SIZE_RANGE.start(), *SIZE_RANGE.end());
    let height = height.clamp(*SIZE_RANGE.start(), *SIZE_RANGE.end());
    let (w, h) = (width as f64, height as f64);
    let mut shapes = vec![Shape::Rect {
        x: 0.0,
        y: 0.0,
        w,
        h,
        fill: WHITE,
        role: Role::Background,
        title: None,
    }];
    let font = 13.0;
    legend(&mut shapes, &chart.series, font);
    if chart.panels.is_empty() {
        shapes.push(Shape::Text {
            x: w / 2.0,
            y: h / 2.0,
            size: font,
            anchor: Anchor::Middle,
            color: INK,
            text: chart.empty.clone(),
        });
    } else {
        let scale = Scale::new(chart, h);
        let panel_w = w / chart.panels.len() as f64;
        for (ti, panel) in chart.panels.iter().enumerate() {
            let left = ti as f64 * panel_w + 52.0;
            let right = (ti + 1) as f64 * panel_w - 14.0;
            draw_panel(&mut shapes, chart, panel, &scale, left, right);
        }
    }
    Figure {
        width,
        height,
        shapes,
    }
}

/// Series `i`'s colour.
fn colour(i: usize) -> Rgb {
    PALETTE[i % PALETTE.len()]
}

/// The legend across the top: a swatch and a name per series.
fn legend(shapes: &mut Vec<Shape>, series: &[String], font: f64) {
    let mut lx = 16.0;
    for (i, m) in series.iter().enumerate() {
        shapes.push(Shape::Rect {
            x: lx,
            y: 12.0,
            w: 14.0,
            h: 14.0,
            fill: colour(i),
            role: Role::LegendSwatch,
            title: None,
        });
        shapes.push(Shape::Text {
            x: lx + 20.0,
            y: 24.0,
            size: font,
            anchor: Anchor::Start,
            color: INK,
            text: m.to_string(),
        });
        lx += 20.0 + estimate_width(m, font) + 24.0;
    }
}

/// The one y scale all panels share, so tasks compare by eye: where the plots stand and how
/// a value maps to a height.
struct Scale {
    step: f64,
    y_max: f64,
    plot_top: f64,
    plot_bottom: f64,
}

impl Scale {
    fn new(chart: &BarChart, h: f64) -> Scale {
        let top = chart.y_max.unwrap_or_else(|| {
            chart
                .panels
                .iter()
                .flat_map(|p| &p.groups)
                .flat_map(|g| &g.bars)
                .map(|b| b.value + b.error.unwrap_or(0.0))
                .filter(|v| v.is_finite())
                .fold(1.0f64, f64::max)
        });
        let step = tick_step(top, 5.0);
        Scale {
            step,
            y_max: (top / step).ceil() * step,
            plot_top: 70.0,
            plot_bottom: h - 46.0,
        }
    }

    fn y(&self, v: f64) -> f64 {
        let plot_h = (self.plot_bottom - self.plot_top).max(1.0);
        self.plot_bottom - (v / self.y_max).clamp(0.0, 1.0) * plot_h
    }
}

/// One panel between `left` and `right`: its title, the y label, the grid with its ticks, the
/// groups of bars with their labels, and the axes.
fn draw_panel(
    shapes: &mut Vec<Shape>,
    chart: &BarChart,
    panel: &Panel,
    scale: &Scale,
    left: f64,
    right: f64,
) {
    let plot_w = (right - left).max(1.0);
    shapes.push(Shape::Text {
        x: (left + right) / 2.0,
        y: 52.0,
        size: 15.0,
        anchor: Anchor::Middle,
        color: INK,
        text: panel.title.clone(),
    });
    shapes.push(Shape::Text {
        x: left - 40.0,
        y: scale.plot_top - 6.0,
        size: 11.0,
        anchor: Anchor::Start,
        color: INK,
        text: chart.y_label.clone(),
    });
    grid(shapes, scale, left, right);
    let series = chart.series.len();
    let group_w = plot_w / panel.groups.len().max(1) as f64;
    // Bars no wider than 60 px, centred in their group.
    let bar_w = (group_w * 0.8 / series.max(1) as f64).min(60.0);
    let bars_w = bar_w * series as f64;
    for (gi, group) in panel.groups.iter().enumerate() {
        let group_left = left + gi as f64 * group_w + (group_w - bars_w) / 2.0;
        for bar in &group.bars {
            draw_bar(
                shapes,
                bar,
                group_left + bar.series as f64 * bar_w,
                bar_w,
                scale,
            );
        }
        shapes.push(Shape::Text {
            x: left + (gi as f64 + 0.5) * group_w,
            y: scale.plot_bottom + 18.0,
            size: 12.0,
            anchor: Anchor::Middle,
            color: INK,
            text: group.label.clone(),
        });
    }
    for (x1, y1, x2, y2) in [
        (left, scale.plot_top, left, scale.plot_bottom),
        (left, scale.plot_bottom, right, scale.plot_bottom),
    ] {
        shapes.push(Shape::Line {
            x1,
            y1,
            x2,
            y2,
            width: 1.0,
            color: INK,
            role: Role::Axis,
        });
    }
}

/// The grid lines and the y ticks' numbers, one per step up to the scale's top.
fn grid(shapes: &mut Vec<Shape>, scale: &Scale, left: f64, right: f64) {
    let mut v = 0.0;
    while v <= scale.y_max + scale.step * 1e-6 {
        let y = scale.y(v);
        shapes.push(Shape::Line {
            x1: left,
            y1: y,
            x2: right,
            y2: y,
            width: 1.0,
            color: GRID,
            role: Role::Grid,
        });
        shapes.push(Shape::Text {
            x: left - 6.0,
            y: y + 4.0,
            size: 11.0,
            anchor: Anchor::End,
            color: INK,
            text: number_label(v),
        });
        v += scale.step;
    }
}

/// One bar at `x`, `bar_w` wide, with its error bar (a line and two caps) when it has one.
fn draw_bar(shapes: &mut Vec<Shape>, bar: &Bar, x: f64, bar_w: f64, scale: &Scale) {
    let y = scale.y(bar.value);
    shapes.push(Shape::Rect {
        x: x + 1.0,
        y,
        w: (bar_w - 2.0).max(1.0),
        h: scale.plot_bottom - y,
        fill: colour(bar.series),
        role: Role::Bar,
        title: Some(bar.title.clone()),
    });
    if let Some(sd) = bar.error.filter(|sd| *sd > 0.0) {
        let cx = x + bar_w / 2.0;
        let (lo, hi) = (scale.y(bar.value - sd), scale.y(bar.value + sd));
        let cap = (bar_w * 0.2).max(2.0);
        for (x1, y1, x2, y2) in [
            (cx, hi, cx, lo),
            (cx - cap, hi, cx + cap, hi),
            (cx - cap, lo, cx + cap, lo),
        ] {
            shapes.push(Shape::Line {
                x1,
                y1,
                x2,
                y2,
                width: 1.5,
                color: INK,
                role: Role::ErrorBar,
            });
        }
    }
}

fn xml_escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            c if (c as u32) < 0x20 && c != '\t' && c != '\n' => {}
            c => out.push(c),
        }
    }
    out
}

/// The figure as a standalone SVG document; bars have `class="bar"`.
pub fn render_svg(figure: &Figure) -> String {
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Verdana, Arial, sans-serif">"#,
        w = figure.width,
        h = figure.height
    );
    for shape in &figure.shapes {
        match shape {
            Shape::Rect {
                x,
                y,
                w,
                h,
                fill,
                role,
                title,
            } => {
                let _ = write!(
                    svg,
                    r#"<rect class="{}" x="{x:.2}" y="{y:.2}" width="{w:.2}" height="{h:.2}" fill="{}""#,
                    role.class(),
                    fill.hex()
                );
                match title {
                    Some(t) => {
                        let _ = writeln!(svg, "><title>{}</title></rect>", xml_escape(t));
                    }
                    None => svg.push_str("/>\n"),
                }
            }
            Shape::Line {
                x1,
                y1,
                x2,
                y2,
                width,
                color,
                role,
            } => {
                let _ = writeln!(
                    svg,
                    r#"<line class="{}" x1="{x1:.2}" y1="{y1:.2}" x2="{x2:.2}" y2="{y2:.2}" stroke="{}" stroke-width="{width}"/>"#,
                    role.class(),
                    color.hex()
                );
            }
            Shape::Text {
                x,
                y,
                size,
                anchor,
                color,
                text,
            } => {
                let anchor = match anchor {
                    Anchor::Start => "start",
                    Anchor::Middle => "middle",
                    Anchor::End => "end",
                };
                let _ = writeln!(
                    svg,
                    r#"<text class="{}" x="{x:.2}" y="{y:.2}" font-size="{size}" text-anchor="{anchor}" fill="{}">{}</text>"#,
                    Role::Label.class(),
                    color.hex(),
                    xml_escape(text)
                );
            }
        }
    }
    svg.push_str("</svg>\n");
    svg
}

/// Why the PNG could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PngError {
    #[error("the font is not a TrueType/OpenType font the renderer can read")]
    BadFont,
    #[error("encoding the PNG: {0}")]
    Encode(#[from] png::EncodingError),
}

/// An RGB canvas.
struct Canvas {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
}

impl Canvas {
    fn fill(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Rgb) {
        let clamp_x = |v: f64| (v.round().max(0.0) as usize).min(self.width);
        let clamp_y = |v: f64| (v.round().max(0.0) as usize).min(self.height);
        let (xa, xb) = (clamp_x(x0.min(x1)), clamp_x(x0.max(x1)));
        let (ya, yb) = (clamp_y(y0.min(y1)), clamp_y(y0.max(y1)));
        for y in ya..yb {
            let row = y * self.width * 3;
            for x in xa..xb {
                let i = row + x * 3;
                self.pixels[i..i + 3].copy_from_slice(&[c.0, c.1, c.2]);
            }
        }
    }

    fn blend(&mut self, x: i64, y: i64, c: Rgb, coverage: f32) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return;
        }
        let a = coverage.clamp(0.0, 1.0);
        let i = (y as usize * self.width + x as usize) * 3;
        for (k, v) in [c.0, c.1, c.2].into_iter().enumerate() {
            let old = self.pixels[i + k] as f32;
            self.pixels[i + k] = (old + (v as f32 - old) * a).round() as u8;
        }
    }

    fn text(&mut self, font: &ab_glyph::FontRef<'_>, shape: (f64, f64, f64, Anchor, Rgb, &str)) {
        use ab_glyph::{Font, PxScale, ScaleFont, point};
        let (x, y, size, anchor, color, text) = shape;
        let em_to_height = font.height_unscaled() / font.units_per_em().unwrap_or(1000.0);
        let scale = PxScale::from((size as f32) * em_to_height);
        let scaled = font.as_scaled(scale);
        let mut caret = 0.0f32;
        let mut previous = None;
        let mut glyphs = Vec::new();
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            if let Some(p) = previous {
                caret += scaled.kern(p, id);
            }
            glyphs.push((id, caret));
            caret += scaled.h_advance(id);
            previous = Some(id);
        }
        let start = x as f32
            - match anchor {
                Anchor::Start => 0.0,
                Anchor::Middle => caret / 2.0,
                Anchor::End => caret,
            };
        for (id, dx) in glyphs {
            let glyph = id.with_scale_and_position(scale, point(start + dx, y as f32));
            if let Some(outline) = font.outline_glyph(glyph) {
                let bounds = outline.px_bounds();
                outline.draw(|gx, gy, coverage| {
                    self.blend(
                        bounds.min.x as i64 + gx as i64,
                        bounds.min.y as i64 + gy as i64,
                        color,
                        coverage,
                    );
                });
            }
        }
    }
}

/// The figure as a PNG of `figure.width` × `figure.height`. Without `font` (TTF/OTF bytes) the
/// text is left out.
pub fn render_png(figure: &Figure, font: Option<&[u8]>) -> Result<Vec<u8>, PngError> {
    let font = match font {
        Some(bytes) => {
            Some(ab_glyph::FontRef::try_from_slice(bytes).map_err(|_| PngError::BadFont)?)
        }
        None => None,
    };
    let (width, height) = (figure.width as usize, figure.height as usize);
    let mut canvas = Canvas {
        width,
        height,
        pixels: vec![255; width * height * 3],
    };
    for shape in &figure.shapes {
        match shape {
            Shape::Rect {
                x, y, w, h, fill, ..
            } => canvas.fill(*x, *y, x + w, y + h, *fill),
            Shape::Line {
                x1,
                y1,
                x2,
                y2,
                width,
                color,
                ..
            } => {
                let half = width / 2.0;
                if x1 == x2 {
                    canvas.fill(x1 - half, *y1, x1 + half, *y2, *color);
                } else {
                    canvas.fill(*x1, y1 - half, *x2, y2 + half, *color);
                }
            }
            Shape::Text {
                x,
                y,
                size,
                anchor,
                color,
                text,
            } => {
                if let Some(font) = &font {
                    canvas.text(font, (*x, *y, *size, *anchor, *color, text));
                }
            }
        }
    }
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, figure.width, figure.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&canvas.pixels)?;
        writer.finish()?;
    }
    Ok(out)
}

/// Where fonts usually are (Debian's fonts-dejavu-core first).
pub const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "/Library/Fonts/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// The first candidate font that exists and parses, with its bytes.
pub fn find_system_font() -> Option<(PathBuf, Vec<u8>)> {
    FONT_CANDIDATES
        .iter()
        .map(Path::new)
        .find_map(|p| load_font(p).map(|bytes| (p.to_path_buf(), bytes)))
}

/// The bytes of the font at `path`, if it can be read and parsed.
pub fn load_font(path: &Path) -> Option<Vec<u8>> {
    let bytes = std::fs::read(path).ok()?;
    ab_glyph::FontRef::try_from_slice(&bytes).ok()?;
    Some(bytes)
}
