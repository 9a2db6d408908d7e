//! Pictures for reports: a frame with the detected corners drawn, line plots (the demo's press depth)
//! and predicted-vs-measured parity plots (the wrench calibration).
//!
//! Drawing goes through plotters' bitmap backend into an RGB buffer that the `image` crate writes as
//! PNG. Text uses DejaVu Sans (`assets/fonts/`, Bitstream Vera licence), compiled into the binary and
//! registered with plotters once, so no system font is needed.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Context, Result};
use fingereye_sense::TagReport;
use image::{GrayImage, RgbImage};
use plotters::prelude::*;
use plotters::style::FontStyle;

/// The font family name under which the bundled font is registered.
pub const FONT: &str = "sans-serif";

/// DejaVu Sans, bundled (see `assets/fonts/LICENSE-DejaVu.txt`).
static FONT_BYTES: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// Registers the bundled font with plotters (once per process).
pub fn register_font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!(
            "the bundled font assets/fonts/DejaVuSans.ttf could not be loaded"
        ))
    }
}

/// Turns a plotters error into an anyhow error (plotters' errors are not all `Send + Sync`).
fn plot_err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e}")
}

/// Scale of the detections picture relative to the camera image.
pub const DETECTIONS_SCALE: u32 = 2;

/// Draws the detected tags over a grey frame, scaled up [`DETECTIONS_SCALE`]×: a cross per corner
/// (top-left red, the others green; tags the pose rejected in orange), the quad outline, and the id
/// near the tag centre; `title` goes at the top.
pub fn detections_image(gray: &GrayImage, tags: &[TagReport], title: &str) -> Result<RgbImage> {
    register_font()?;
    let s = DETECTIONS_SCALE;
    let (w, h) = (gray.width() * s, gray.height() * s);
    let mut rgb = RgbImage::new(w, h);
    for (x, y, p) in rgb.enumerate_pixels_mut() {
        let v = gray.get_pixel(x / s, y / s).0[0];
        *p = image::Rgb([v, v, v]);
    }
    let mut buf = rgb.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        // Pixel centre (u, v) of the camera image (OpenCV convention) in the scaled picture.
        let to_px = |u: f64, v: f64| {
            let k = f64::from(s);
            (
                (k * u + (k - 1.0) / 2.0).round() as i32,
                (k * v + (k - 1.0) / 2.0).round() as i32,
            )
        };
        let arm = 6;
        for t in tags {
            if !t.corners.iter().all(|c| c.x.is_finite() && c.y.is_finite()) {
                continue;
            }
            let outline = if t.used {
                RGBColor(255, 220, 0)
            } else {
                RGBColor(255, 140, 0)
            };
            let pts: Vec<(i32, i32)> = t
                .corners
                .iter()
                .chain(t.corners.first())
                .map(|c| to_px(c.x, c.y))
                .collect();
            root.draw(&PathElement::new(pts, outline.stroke_width(1)))
                .map_err(plot_err)?;
            for (k, c) in t.corners.iter().enumerate() {
                let color = match (k, t.used) {
                    (0, _) => RED,
                    (_, true) => GREEN,
                    (_, false) => RGBColor(255, 140, 0),
                };
                let (x, y) = to_px(c.x, c.y);
                root.draw(&PathElement::new(
                    vec![(x - arm, y), (x + arm, y)],
                    color.stroke_width(2),
                ))
                .map_err(plot_err)?;
                root.draw(&PathElement::new(
                    vec![(x, y - arm), (x, y + arm)],
                    color.stroke_width(2),
                ))
                .map_err(plot_err)?;
            }
            let cu = t.corners.iter().map(|c| c.x).sum::<f64>() / 4.0;
            let cv = t.corners.iter().map(|c| c.y).sum::<f64>() / 4.0;
            let (x, y) = to_px(cu, cv);
            let style = TextStyle::from((FONT, 22).into_font()).color(&RGBColor(0, 160, 255));
            root.draw(&Text::new(format!("{}", t.id), (x - 10, y - 11), style))
                .map_err(plot_err)?;
        }
        let style = TextStyle::from((FONT, 24).into_font()).color(&RGBColor(255, 255, 255));
        root.draw(&Rectangle::new(
            [(0, 0), (w as i32, 34)],
            RGBColor(0, 0, 0).filled(),
        ))
        .map_err(plot_err)?;
        root.draw(&Text::new(title.to_owned(), (8, 5), style))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    RgbImage::from_raw(w, h, buf).context("building the detections picture")
}

/// Decimals that tell a plot's tick labels apart over an axis spanning `range`.
fn decimals(range: f64) -> usize {
    if !(range.is_finite() && range > 0.0) {
        return 0;
    }
    // About ten ticks: one significant digit of a tenth of the range.
    (-(range / 10.0).log10().floor()).clamp(0.0, 6.0) as usize
}

/// The figures on one white sheet, `columns` wide, in order.
pub fn contact_sheet(figures: &[RgbImage], columns: usize) -> RgbImage {
    let columns = columns.max(1);
    let (w, h) = figures.first().map_or((1, 1), |f| (f.width(), f.height()));
    let rows = figures.len().div_ceil(columns).max(1);
    let mut sheet = RgbImage::from_pixel(w * columns as u32, h * rows as u32, image::Rgb([255; 3]));
    for (i, f) in figures.iter().enumerate() {
        let (c, r) = ((i % columns) as i64, (i / columns) as i64);
        image::imageops::overlay(&mut sheet, f, c * i64::from(w), r * i64::from(h));
    }
    sheet
}

/// One series of a line plot.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// (x, y) points; non-finite y values are left out.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub color: RGBColor,
    /// Draw a marker at each point.
    pub markers: bool,
}

/// A line plot of several series with axis labels and a legend, as an RGB image.
pub fn line_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    size: (u32, u32),
) -> Result<RgbImage> {
    register_font()?;
    let (w, h) = size;
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().filter(finite).copied())
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = all.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    if all.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.08).max(1e-9);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 24))
            .margin(14)
            .x_label_area_size(46)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FONT, 15))
            .x_label_formatter(&|x| format!("{x:.*}", decimals(x1 - x0)))
            .y_label_formatter(&|y| format!("{y:.*}", decimals(y1 - y0)))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(plot_err)?;
        for s in series {
            let pts: Vec<(f64, f64)> = s.points.iter().filter(finite).copied().collect();
            let color = s.color;
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(plot_err)?
                .label(s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            if s.markers {
                chart
                    .draw_series(
                        pts.iter()
                            .map(|&(x, y)| Circle::new((x, y), 3, color.filled())),
                    )
                    .map_err(plot_err)?;
            }
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    RgbImage::from_raw(w, h, buf).context("building the plot image")
}

/// A predicted-vs-measured scatter plot: each series as dots, plus the y = x line, with equal axis
/// ranges so the line is the diagonal.
pub fn parity_plot(
    title: &str,
    axis_label: &str,
    series: &[Series<'_>],
    size: (u32, u32),
) -> Result<RgbImage> {
    register_font()?;
    let (w, h) = size;
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.points.iter().filter(finite))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &(x, y)| {
            (a.min(x).min(y), b.max(x).max(y))
        });
    let (lo, hi) = if lo < hi {
        let pad = (hi - lo) * 0.05;
        (lo - pad, hi + pad)
    } else if lo.is_finite() {
        (lo - 1.0, lo + 1.0)
    } else {
        (0.0, 1.0)
    };
    let span = hi - lo;
    let digits = if span >= 100.0 {
        0
    } else if span >= 10.0 {
        1
    } else if span >= 1.0 {
        2
    } else {
        3
    };
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 22))
            .margin(14)
            .x_label_area_size(46)
            .y_label_area_size(70)
            .build_cartesian_2d(lo..hi, lo..hi)
            .map_err(plot_err)?;
        let fmt = move |v: &f64| format!("{v:.digits$}");
        chart
            .configure_mesh()
            .x_desc(format!("measured {axis_label}"))
            .y_desc(format!("predicted {axis_label}"))
            .label_style((FONT, 14))
            .x_label_formatter(&fmt)
            .y_label_formatter(&fmt)
            .axis_desc_style((FONT, 16))
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(LineSeries::new(
                vec![(lo, lo), (hi, hi)],
                BLACK.mix(0.5).stroke_width(1),
            ))
            .map_err(plot_err)?
            .label("y = x")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
        for s in series {
            let color = s.color;
            chart
                .draw_series(
                    s.points
                        .iter()
                        .filter(finite)
                        .map(|&(x, y)| Circle::new((x, y), 2, color.filled())),
                )
                .map_err(plot_err)?
                .label(s.label)
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    RgbImage::from_raw(w, h, buf).context("building the parity plot image")
}

/// Writes an RGB image as PNG.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    img.save_with_format(path, image::ImageFormat::Png)
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn tick_labels_get_the_decimals_their_axis_needs() {
        assert_eq!(decimals(100.0), 0);
        assert_eq!(decimals(20.0), 0);
        assert_eq!(decimals(5.0), 1);
        assert_eq!(decimals(0.74), 2);
        assert_eq!(decimals(0.0), 0);
        assert_eq!(decimals(f64::NAN), 0);
    }

    #[test]
    fn pictures_draw_without_error() {
        let gray = GrayImage::from_pixel(64, 64, image::Luma([128]));
        let tag = TagReport {
            id: 7,
            corners: [
                Vector2::new(10.0, 25.0),
                Vector2::new(30.0, 25.0),
                Vector2::new(30.0, 45.0),
                Vector2::new(10.0, 45.0),
            ],
            edge_rms_px: 0.1,
            used: true,
        };
        let img = detections_image(&gray, &[tag], "test").expect("draws");
        assert_eq!(img.dimensions(), (128, 128));
        // The TL cross is red at (2·10 + 0.5, 2·25 + 0.5), below the title bar.
        assert_eq!(img.get_pixel(21, 51).0, [255, 0, 0]);
        let plot = line_plot(
            "t",
            "x",
            "y",
            &[Series {
                label: "a",
                points: vec![(0.0, 0.0), (1.0, 2.0), (2.0, f64::NAN)],
                color: BLUE,
                markers: true,
            }],
            (320, 240),
        )
        .expect("plots");
        assert_eq!(plot.dimensions(), (320, 240));
        let empty = line_plot("t", "x", "y", &[], (100, 80));
        assert!(empty.is_ok());
        let parity = parity_plot(
            "p",
            "fx (mN)",
            &[Series {
                label: "held out",
                points: vec![(0.0, 0.1), (5.0, 4.9), (f64::NAN, 1.0)],
                color: BLUE,
                markers: true,
            }],
            (300, 300),
        )
        .expect("plots");
        assert_eq!(parity.dimensions(), (300, 300));
    }
}
