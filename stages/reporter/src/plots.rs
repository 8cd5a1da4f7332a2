//! Plots: the symmetry space (sec. 3.3, fig. 5-6) — the candidate maps embedded in R² by
//! classical MDS, each a dot coloured by its distortion over a background that interpolates
//! the distortion across the plane, one panel per ε for a sweep — and the Princeton error
//! curves of DESIGN.md §5.

use std::path::Path;

use plotters::prelude::*;

use crate::atomic::write_atomically;
use crate::colour::distortion_colour;
use crate::render::{Image, png_bytes};
use crate::{ReportError, font};

/// The largest threshold of a Princeton error curve (errors relative to √area).
pub const PRINCETON_MAX_ERROR: f64 = 0.25;

/// One panel of a symmetry-space picture: the maps found at one ε.
#[derive(Debug, Clone, Copy)]
pub struct SymmetrySpacePanel<'a> {
    /// Title drawn over the panel (e.g. "ε = 0.1, 155 maps").
    pub title: &'a str,
    /// Each map's position from [`crate::classical_mds`].
    pub points: &'a [[f64; 2]],
    /// Each map's distortion (eq. 6), on the scale the search reports.
    pub distortions: &'a [f64],
}

/// Side of one square panel in pixels, and the band above it for the title.
const TITLE_BAND: u32 = 28;
/// The legend line below the panels.
const LEGEND_BAND: u32 = 24;

/// The symmetry-space picture: panels side by side, `panel_size` pixels square each, one
/// distortion colour scale shared by all (red lowest, blue highest). The background of each
/// panel is Shepard's inverse-squared-distance interpolation of the distortions (fig. 5).
pub fn symmetry_space_image(
    panels: &[SymmetrySpacePanel<'_>],
    panel_size: u32,
) -> Result<Image, ReportError> {
    if panels.is_empty() || panel_size < 32 {
        return Err(ReportError::BadInput(format!(
            "a symmetry-space picture needs at least one panel of at least 32 pixels ({} panels of {panel_size})",
            panels.len()
        )));
    }
    for (i, p) in panels.iter().enumerate() {
        if p.points.is_empty()
            || p.points.len() != p.distortions.len()
            || p.points
                .iter()
                .flatten()
                .chain(p.distortions)
                .any(|x| !x.is_finite())
        {
            return Err(ReportError::BadInput(format!(
                "symmetry-space panel {i}: {} points and {} distortions (need equal, at least one, finite)",
                p.points.len(),
                p.distortions.len()
            )));
        }
    }
    let all = panels.iter().flat_map(|p| p.distortions.iter().copied());
    let (low, high) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
        (lo.min(d), hi.max(d))
    });
    let width = panel_size * panels.len() as u32;
    let height = TITLE_BAND + panel_size + LEGEND_BAND;
    let mut image = Image::filled(width, height, [255, 255, 255]);
    let frames: Vec<Frame> = panels
        .iter()
        .enumerate()
        .map(|(i, p)| Frame::fit(p.points, i as u32 * panel_size, TITLE_BAND, panel_size))
        .collect();
    for (panel, frame) in panels.iter().zip(&frames) {
        paint_background(&mut image, panel, frame, low, high);
    }
    draw_dots_and_titles(&mut image, panels, &frames, panel_size, (low, high))?;
    Ok(image)
}

/// Writes [`symmetry_space_image`] as a PNG, atomically.
pub fn write_symmetry_space_png(
    path: &Path,
    panels: &[SymmetrySpacePanel<'_>],
    panel_size: u32,
) -> Result<(), ReportError> {
    let image = symmetry_space_image(panels, panel_size)?;
    write_atomically(path, &png_bytes(&image)?)
}

/// Maps a panel's MDS coordinates to pixels: the points' bounding box, made square and
/// padded by 8 %, over the panel's square.
#[derive(Debug, Clone, Copy)]
struct Frame {
    x0: u32,
    y0: u32,
    size: u32,
    centre: [f64; 2],
    /// Pixels per MDS unit.
    scale: f64,
}

impl Frame {
    fn fit(points: &[[f64; 2]], x0: u32, y0: u32, size: u32) -> Self {
        let (lo, hi) = points.iter().fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p[0]), lo[1].min(p[1])],
                    [hi[0].max(p[0]), hi[1].max(p[1])],
                )
            },
        );
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-12);
        Self {
            x0,
            y0,
            size,
            centre: [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])],
            scale: size as f64 / (1.16 * extent),
        }
    }

    fn to_pixel(self, p: [f64; 2]) -> (i32, i32) {
        let half = 0.5 * self.size as f64;
        (
            (self.x0 as f64 + half + self.scale * (p[0] - self.centre[0])).round() as i32,
            (self.y0 as f64 + half - self.scale * (p[1] - self.centre[1])).round() as i32,
        )
    }

    fn to_plane(self, x: u32, y: u32) -> [f64; 2] {
        let half = 0.5 * self.size as f64;
        [
            self.centre[0] + (x as f64 + 0.5 - self.x0 as f64 - half) / self.scale,
            self.centre[1] - (y as f64 + 0.5 - self.y0 as f64 - half) / self.scale,
        ]
    }
}

/// Shepard interpolation of the panel's distortions at every pixel, lightened towards
/// white so the dots stand out.
fn paint_background(
    image: &mut Image,
    panel: &SymmetrySpacePanel<'_>,
    frame: &Frame,
    low: f64,
    high: f64,
) {
    // Softening: a tenth of a pixel, so a pixel on a point takes that point's value.
    let soft = (0.1 / frame.scale).powi(2);
    for y in frame.y0..frame.y0 + frame.size {
        for x in frame.x0..frame.x0 + frame.size {
            let q = frame.to_plane(x, y);
            let (mut weighted, mut total) = (0.0, 0.0);
            for (p, d) in panel.points.iter().zip(panel.distortions) {
                let w = 1.0 / ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + soft);
                weighted += w * d;
                total += w;
            }
            let c = distortion_colour(weighted / total, low, high);
            let i = 3 * (y as usize * image.width as usize + x as usize);
            for (pixel, channel) in image.pixels[i..i + 3].iter_mut().zip(c) {
                *pixel = (0.55 * channel as f64 + 0.45 * 255.0) as u8;
            }
        }
    }
}

/// Dots (full colour, black rim), panel titles, and the colour-scale legend.
fn draw_dots_and_titles(
    image: &mut Image,
    panels: &[SymmetrySpacePanel<'_>],
    frames: &[Frame],
    panel_size: u32,
    (low, high): (f64, f64),
) -> Result<(), ReportError> {
    let fail = |message: String| ReportError::Draw {
        path: "symmetry space".into(),
        message,
    };
    font::ensure_registered().map_err(fail)?;
    let (width, height) = (image.width, image.height);
    let root = BitMapBackend::with_buffer(&mut image.pixels, (width, height)).into_drawing_area();
    let text = TextStyle::from((font::FAMILY, 15.0).into_font()).color(&BLACK);
    let radius = (panel_size / 80).clamp(3, 8) as i32;
    for (panel, frame) in panels.iter().zip(frames) {
        root.draw_text(panel.title, &text, (frame.x0 as i32 + 8, 6))
            .map_err(|e| fail(e.to_string()))?;
        root.draw(&Rectangle::new(
            [
                (frame.x0 as i32, frame.y0 as i32),
                (
                    (frame.x0 + frame.size) as i32 - 1,
                    (frame.y0 + frame.size) as i32 - 1,
                ),
            ],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| fail(e.to_string()))?;
        // Highest distortion first, so the symmetries (lowest) end on top.
        let mut order: Vec<usize> = (0..panel.points.len()).collect();
        order.sort_by(|&a, &b| panel.distortions[b].total_cmp(&panel.distortions[a]));
        for i in order {
            let centre = frame.to_pixel(panel.points[i]);
            let [r, g, b] = distortion_colour(panel.distortions[i], low, high);
            root.draw(&Circle::new(centre, radius, RGBColor(r, g, b).filled()))
                .map_err(|e| fail(e.to_string()))?;
            root.draw(&Circle::new(centre, radius, BLACK.stroke_width(1)))
                .map_err(|e| fail(e.to_string()))?;
        }
    }
    let legend = format!("distortion: red {low:.4} to blue {high:.4}");
    root.draw_text(&legend, &text, (8, (height - LEGEND_BAND + 5) as i32))
        .map_err(|e| fail(e.to_string()))?;
    root.present().map_err(|e| fail(e.to_string()))
}

/// One line of a Princeton error-curve plot: a method or a group of meshes, as the fraction
/// of vertices whose geodesic error / √area is at most each threshold (DESIGN.md §5; the
/// evaluation crate computes it).
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorCurve {
    /// Legend entry.
    pub label: String,
    /// Thresholds, ascending, within [0, 0.25].
    pub thresholds: Vec<f64>,
    /// Fraction of vertices within each threshold.
    pub fractions: Vec<f64>,
}

/// The Princeton error-curve plot: fraction of vertices below a geodesic-error threshold,
/// thresholds over [0, 0.25], one line per curve, with a legend.
pub fn error_curves_image(
    curves: &[ErrorCurve],
    title: &str,
    (width, height): (u32, u32),
) -> Result<Image, ReportError> {
    if curves.is_empty()
        || width < 200
        || height < 150
        || curves
            .iter()
            .any(|c| c.thresholds.len() != c.fractions.len())
    {
        return Err(ReportError::BadInput(format!(
            "an error-curve plot needs at least one curve, as many fractions as thresholds, and 200 × 150 pixels ({} curves, {width} × {height})",
            curves.len()
        )));
    }
    let fail = |message: String| ReportError::Draw {
        path: "error curves".into(),
        message,
    };
    font::ensure_registered().map_err(fail)?;
    let mut image = Image::filled(width, height, [255, 255, 255]);
    {
        let root =
            BitMapBackend::with_buffer(&mut image.pixels, (width, height)).into_drawing_area();
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (font::FAMILY, 20.0).into_font())
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..PRINCETON_MAX_ERROR, 0.0..1.0)
            .map_err(|e| fail(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("geodesic error / sqrt(area)")
            .y_desc("fraction of vertices")
            .label_style((font::FAMILY, 14.0).into_font())
            .axis_desc_style((font::FAMILY, 15.0).into_font())
            .draw()
            .map_err(|e| fail(e.to_string()))?;
        for (i, curve) in curves.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    curve
                        .thresholds
                        .iter()
                        .copied()
                        .zip(curve.fractions.iter().copied()),
                    colour.stroke_width(2),
                ))
                .map_err(|e| fail(e.to_string()))?
                .label(curve.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((font::FAMILY, 14.0).into_font())
            .draw()
            .map_err(|e| fail(e.to_string()))?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    Ok(image)
}

/// Writes [`error_curves_image`] (800 × 560 pixels) as a PNG, atomically.
pub fn write_error_curves_png(
    path: &Path,
    curves: &[ErrorCurve],
    title: &str,
) -> Result<(), ReportError> {
    let image = error_curves_image(curves, title, (800, 560))?;
    write_atomically(path, &png_bytes(&image)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetry_space_dots_take_their_distortion_colour() {
        let points = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]];
        let distortions = [0.0, 0.5, 0.8, 1.0];
        let panels = [SymmetrySpacePanel {
            title: "eps 0.2, 4 maps",
            points: &points,
            distortions: &distortions,
        }];
        let image = symmetry_space_image(&panels, 200).unwrap();
        assert_eq!(
            (image.width, image.height),
            (200, 200 + TITLE_BAND + LEGEND_BAND)
        );
        let frame = Frame::fit(&points, 0, TITLE_BAND, 200);
        let (x, y) = frame.to_pixel(points[0]);
        assert_eq!(
            image.pixel(x as u32, y as u32),
            distortion_colour(0.0, 0.0, 1.0)
        );
        let (x, y) = frame.to_pixel(points[3]);
        assert_eq!(
            image.pixel(x as u32, y as u32),
            distortion_colour(1.0, 0.0, 1.0)
        );
        // Halfway between the lowest and the highest dot the background mixes both.
        let (x, y) = frame.to_pixel([-0.5, -0.5]);
        let background = image.pixel(x as u32, y as u32);
        assert_ne!(background, [255, 255, 255]);
    }

    #[test]
    fn error_curves_draw_one_coloured_line_per_curve() {
        let thresholds: Vec<f64> = (0..=50).map(|i| i as f64 * 0.005).collect();
        let curve = |label: &str, scale: f64| ErrorCurve {
            label: label.into(),
            fractions: thresholds.iter().map(|t| (t / scale).min(1.0)).collect(),
            thresholds: thresholds.clone(),
        };
        let curves = [curve("diffusion", 0.1), curve("geodesic", 0.3)];
        let image = error_curves_image(&curves, "error curves", (800, 560)).unwrap();
        for i in 0..2 {
            let RGBAColor(r, g, b, _) = Palette99::pick(i).to_rgba();
            let hits = image.pixels.chunks(3).filter(|p| p == &[r, g, b]).count();
            assert!(hits > 200, "curve {i}: {hits} pixels of its colour");
        }
    }
}
