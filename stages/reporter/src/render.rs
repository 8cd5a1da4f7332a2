//! Pictures of a mesh without a 3D viewer: an orthographic z-buffered rasteriser (vertex
//! colours interpolated across each triangle, two-sided Lambert shading from the viewer's
//! direction), a few views along the mesh's principal axes side by side, a caption drawn
//! with the embedded font, and the PNG encoder every picture of this crate goes through.
//! No crate fits a z-buffer of coloured triangles; text goes through plotters.

use std::path::Path;

use faer::{Mat, Side};
use plotters::prelude::*;

use crate::atomic::write_atomically;
use crate::{ReportError, font};

/// An RGB picture, row-major from the top-left pixel, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// width × height × 3 bytes.
    pub pixels: Vec<u8>,
}

impl Image {
    /// A picture filled with one colour.
    pub fn filled(width: u32, height: u32, colour: [u8; 3]) -> Self {
        Self {
            width,
            height,
            pixels: colour.repeat(width as usize * height as usize),
        }
    }

    /// The colour of pixel (x, y), x to the right, y down.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }

    fn set(&mut self, x: u32, y: u32, colour: [u8; 3]) {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        self.pixels[i..i + 3].copy_from_slice(&colour);
    }
}

/// Where the camera looks from: orthonormal screen axes in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// World direction drawn to the right.
    pub right: [f64; 3],
    /// World direction drawn upwards.
    pub up: [f64; 3],
    /// World direction pointing at the viewer (depth grows towards it).
    pub toward: [f64; 3],
}

/// Which side of the mesh a view shows, relative to its principal axes (largest variance
/// drawn upwards, least variance towards the viewer in the front view; each axis signed so
/// that its largest world coordinate is positive).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Looking along the axis of least variance.
    Front,
    /// The front view from behind.
    Back,
    /// Looking along the middle axis.
    Side,
}

/// Size and look of a multi-view picture; `Default` gives front, side and back views of
/// 320 × 400 pixels on white, with a 40-pixel caption band.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderParams {
    /// The views, drawn left to right.
    pub views: Vec<View>,
    /// Width of one view in pixels.
    pub view_width: u32,
    /// Height of one view in pixels (the caption band comes on top).
    pub view_height: u32,
    /// Height of the caption band in pixels (0: no caption).
    pub caption_height: u32,
    /// Background colour.
    pub background: [u8; 3],
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            views: vec![View::Front, View::Side, View::Back],
            view_width: 320,
            view_height: 400,
            caption_height: 40,
            background: [255, 255, 255],
        }
    }
}

/// The cameras of `views` from the principal axes of `positions`.
pub fn principal_cameras(
    positions: &[[f64; 3]],
    views: &[View],
) -> Result<Vec<Camera>, ReportError> {
    let n = positions.len().max(1) as f64;
    let centre: [f64; 3] = std::array::from_fn(|k| positions.iter().map(|p| p[k]).sum::<f64>() / n);
    let covariance = Mat::from_fn(3, 3, |r, c| {
        positions
            .iter()
            .map(|p| (p[r] - centre[r]) * (p[c] - centre[c]))
            .sum::<f64>()
            / n
    });
    let eigen = covariance
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| ReportError::Eigen("the render's principal axes"))?;
    let u = eigen.U();
    // Each axis signed so its largest world component is positive: meshes stored y-up or
    // z-up come out upright.
    let axis = |c: usize| {
        let a = [u[(0, c)], u[(1, c)], u[(2, c)]];
        let largest = (0..3)
            .max_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs()))
            .unwrap_or(0);
        if a[largest] < 0.0 { a.map(|x| -x) } else { a }
    };
    // Ascending eigenvalues: column 2 is the longest axis, column 0 the shortest.
    let (long, middle, short) = (axis(2), axis(1), axis(0));
    Ok(views
        .iter()
        .map(|view| {
            let right = match view {
                View::Front => middle,
                View::Back => middle.map(|x| -x),
                View::Side => short,
            };
            Camera {
                right,
                up: long,
                toward: cross(right, long),
            }
        })
        .collect())
}

/// Draws the mesh into the rectangle (`x0`, `y0`, `width`, `height`) of `image` as seen by
/// `camera`, scaled to fit with a small margin. Triangles nearer the viewer hide farther
/// ones; each pixel's colour is the barycentric mix of its triangle's shaded vertex colours.
#[allow(clippy::too_many_arguments)]
pub fn draw_mesh(
    image: &mut Image,
    (x0, y0, width, height): (u32, u32, u32, u32),
    camera: &Camera,
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    colours: &[[u8; 3]],
    margin: f64,
) -> Result<(), ReportError> {
    let n = positions.len();
    if colours.len() != n || triangles.iter().any(|t| t.iter().any(|&c| c as usize >= n)) {
        return Err(ReportError::BadInput(format!(
            "render needs one colour per vertex and triangles within the {n} vertices ({} colours)",
            colours.len()
        )));
    }
    if x0 + width > image.width || y0 + height > image.height || n == 0 {
        return Err(ReportError::BadInput(format!(
            "render rectangle {width}×{height} at ({x0}, {y0}) does not fit a {}×{} picture, or the mesh is empty",
            image.width, image.height
        )));
    }
    let projected: Vec<[f64; 3]> = positions
        .iter()
        .map(|&p| {
            [
                dot(p, camera.right),
                dot(p, camera.up),
                dot(p, camera.toward),
            ]
        })
        .collect();
    let (lo, hi) = projected.iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1])],
                [hi[0].max(p[0]), hi[1].max(p[1])],
            )
        },
    );
    let usable = [
        width as f64 * (1.0 - 2.0 * margin),
        height as f64 * (1.0 - 2.0 * margin),
    ];
    let extent = [(hi[0] - lo[0]).max(1e-300), (hi[1] - lo[1]).max(1e-300)];
    let scale = (usable[0] / extent[0]).min(usable[1] / extent[1]);
    let mid = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let screen: Vec<[f64; 3]> = projected
        .iter()
        .map(|p| {
            [
                x0 as f64 + 0.5 * width as f64 + scale * (p[0] - mid[0]),
                y0 as f64 + 0.5 * height as f64 - scale * (p[1] - mid[1]),
                p[2],
            ]
        })
        .collect();
    let normals = vertex_normals(positions, triangles);
    let shaded: Vec<[f64; 3]> = colours
        .iter()
        .zip(&normals)
        .map(|(c, normal)| {
            let length = dot(*normal, *normal).sqrt();
            let facing = if length > 0.0 {
                (dot(*normal, camera.toward) / length).abs()
            } else {
                1.0
            };
            let light = 0.35 + 0.65 * facing;
            c.map(|x| x as f64 * light)
        })
        .collect();
    let mut depth = vec![f64::NEG_INFINITY; width as usize * height as usize];
    for t in triangles {
        let [a, b, c] = t.map(|i| screen[i as usize]);
        let area = edge(a, b, c);
        if area.abs() < 1e-12 {
            continue;
        }
        let min_x = a[0].min(b[0]).min(c[0]).floor().max(x0 as f64) as u32;
        let max_x = a[0]
            .max(b[0])
            .max(c[0])
            .ceil()
            .min((x0 + width) as f64 - 1.0) as i64;
        let min_y = a[1].min(b[1]).min(c[1]).floor().max(y0 as f64) as u32;
        let max_y = a[1]
            .max(b[1])
            .max(c[1])
            .ceil()
            .min((y0 + height) as f64 - 1.0) as i64;
        for py in min_y as i64..=max_y {
            for px in min_x as i64..=max_x {
                let p = [px as f64 + 0.5, py as f64 + 0.5, 0.0];
                let w = [
                    edge(b, c, p) / area,
                    edge(c, a, p) / area,
                    edge(a, b, p) / area,
                ];
                if w.iter().any(|&x| x < 0.0) {
                    continue;
                }
                let z = w[0] * a[2] + w[1] * b[2] + w[2] * c[2];
                let slot =
                    (py as usize - y0 as usize) * width as usize + (px as usize - x0 as usize);
                if z <= depth[slot] {
                    continue;
                }
                depth[slot] = z;
                let colour: [u8; 3] = std::array::from_fn(|k| {
                    (w[0] * shaded[t[0] as usize][k]
                        + w[1] * shaded[t[1] as usize][k]
                        + w[2] * shaded[t[2] as usize][k])
                        .round()
                        .clamp(0.0, 255.0) as u8
                });
                image.set(px as u32, py as u32, colour);
            }
        }
    }
    Ok(())
}

/// Front/side/back views of a coloured mesh side by side, with `caption` (one line per
/// entry) in a band on top: the picture of one asymmetry map or one symmetry.
pub fn render_views(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    colours: &[[u8; 3]],
    caption: &[String],
    params: &RenderParams,
) -> Result<Image, ReportError> {
    let count = params.views.len().max(1) as u32;
    let mut image = Image::filled(
        params.view_width * count,
        params.view_height + params.caption_height,
        params.background,
    );
    for (i, camera) in principal_cameras(positions, &params.views)?
        .iter()
        .enumerate()
    {
        draw_mesh(
            &mut image,
            (
                i as u32 * params.view_width,
                params.caption_height,
                params.view_width,
                params.view_height,
            ),
            camera,
            positions,
            triangles,
            colours,
            0.04,
        )?;
    }
    if params.caption_height > 0 && !caption.is_empty() {
        let line = (params.caption_height / caption.len() as u32).clamp(8, 22);
        draw_text_lines(&mut image, caption, (8, 2), line)?;
    }
    Ok(image)
}

/// Draws `lines` in black, `line_height` pixels apart, from `origin` (top-left).
pub(crate) fn draw_text_lines(
    image: &mut Image,
    lines: &[String],
    origin: (i32, i32),
    line_height: u32,
) -> Result<(), ReportError> {
    let fail = |message: String| ReportError::Draw {
        path: "caption".into(),
        message,
    };
    font::ensure_registered().map_err(fail)?;
    let (width, height) = (image.width, image.height);
    let root = BitMapBackend::with_buffer(&mut image.pixels, (width, height)).into_drawing_area();
    let style = TextStyle::from((font::FAMILY, line_height as f64 * 0.8).into_font()).color(&BLACK);
    for (i, line) in lines.iter().enumerate() {
        root.draw_text(
            line,
            &style,
            (origin.0, origin.1 + (i as u32 * line_height) as i32),
        )
        .map_err(|e| fail(e.to_string()))?;
    }
    root.present().map_err(|e| fail(e.to_string()))
}

/// The PNG encoding of `image` (8-bit RGB).
pub fn png_bytes(image: &Image) -> Result<Vec<u8>, ReportError> {
    let fail = |e: png::EncodingError| ReportError::Draw {
        path: "png".into(),
        message: e.to_string(),
    };
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, image.width, image.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(fail)?;
    writer.write_image_data(&image.pixels).map_err(fail)?;
    writer.finish().map_err(fail)?;
    Ok(out)
}

/// Writes `image` as a PNG file, atomically.
pub fn write_png(path: &Path, image: &Image) -> Result<(), ReportError> {
    let bytes = png_bytes(image).map_err(|e| match e {
        ReportError::Draw { message, .. } => ReportError::Draw {
            path: path.to_path_buf(),
            message,
        },
        other => other,
    })?;
    write_atomically(path, &bytes)
}

/// Area-weighted vertex normals (unnormalised).
fn vertex_normals(positions: &[[f64; 3]], triangles: &[[u32; 3]]) -> Vec<[f64; 3]> {
    let mut normals = vec![[0.0; 3]; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let face = cross(sub(b, a), sub(c, a));
        for &i in t {
            for k in 0..3 {
                normals[i as usize][k] += face[k];
            }
        }
    }
    normals
}

/// Twice the signed area of the screen triangle (a, b, p).
fn edge(a: [f64; 3], b: [f64; 3], p: [f64; 3]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    const FACING: Camera = Camera {
        right: [1.0, 0.0, 0.0],
        up: [0.0, 1.0, 0.0],
        toward: [0.0, 0.0, 1.0],
    };

    #[test]
    fn draws_a_known_triangle_where_expected() {
        // The lower-left half of the square [0,1]² facing the viewer, red, no margin: in a
        // 100 × 100 picture it covers the pixels below the diagonal from the top-left corner
        // to the bottom-right one (x < y, y down).
        let positions = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let mut image = Image::filled(100, 100, [255, 255, 255]);
        draw_mesh(
            &mut image,
            (0, 0, 100, 100),
            &FACING,
            &positions,
            &[[0, 1, 2]],
            &[[255, 0, 0]; 3],
            0.0,
        )
        .unwrap();
        // Facing the viewer: full light, the vertex colour exactly.
        assert_eq!(image.pixel(10, 90), [255, 0, 0]);
        assert_eq!(image.pixel(20, 70), [255, 0, 0]);
        assert_eq!(image.pixel(90, 10), [255, 255, 255]);
        assert_eq!(image.pixel(70, 20), [255, 255, 255]);
        let red = (0..100)
            .flat_map(|y| (0..100).map(move |x| (x, y)))
            .filter(|&(x, y)| image.pixel(x, y) == [255, 0, 0])
            .count();
        // Pixel centres strictly below the diagonal: 100·99/2 = 4,950, plus the 100 on it.
        assert!((4950..=5050).contains(&red), "{red} red pixels");
    }

    #[test]
    fn the_nearer_triangle_hides_the_farther() {
        let positions = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
        ];
        let colours = [
            [0, 0, 255],
            [0, 0, 255],
            [0, 0, 255],
            [0, 255, 0],
            [0, 255, 0],
            [0, 255, 0],
        ];
        for order in [[[0, 1, 2], [3, 4, 5]], [[3, 4, 5], [0, 1, 2]]] {
            let mut image = Image::filled(50, 50, [255, 255, 255]);
            draw_mesh(
                &mut image,
                (0, 0, 50, 50),
                &FACING,
                &positions,
                &order,
                &colours,
                0.0,
            )
            .unwrap();
            assert_eq!(image.pixel(5, 45), [0, 255, 0]);
        }
    }

    #[test]
    fn caption_and_views_fill_their_bands() {
        let positions = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 0.5],
        ];
        let triangles = [[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]];
        let params = RenderParams::default();
        let image = render_views(
            &positions,
            &triangles,
            &[[200, 50, 50]; 4],
            &["distortion 0.0123".to_string()],
            &params,
        )
        .unwrap();
        assert_eq!((image.width, image.height), (960, 440));
        let dark_in_caption = (0..image.width)
            .flat_map(|x| (0..40).map(move |y| (x, y)))
            .filter(|&(x, y)| image.pixel(x, y).iter().all(|&c| c < 128))
            .count();
        assert!(dark_in_caption > 50, "{dark_in_caption} text pixels");
        for view in 0..3 {
            let coloured = (view * 320..(view + 1) * 320)
                .flat_map(|x| (40..440).map(move |y| (x, y)))
                .filter(|&(x, y)| image.pixel(x, y) != [255, 255, 255])
                .count();
            assert!(coloured > 1000, "view {view}: {coloured} mesh pixels");
        }
        let png = png_bytes(&image).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
