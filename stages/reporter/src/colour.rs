//! Vertex colours: the local-asymmetry heat map (fig. 3, high asymmetry in blue) and a
//! colour function invariant under a map, so that symmetric parts share a colour (fig. 1).

use diffsym_distance::{DiffusionEmbedding, SurfacePoint};
use plotters::style::RGBColor;
use plotters::style::colors::colormaps::{ColorMap, DerivedColorMap};

use crate::ReportError;

/// Local asymmetry: light grey where the map is isometric, deep blue where it breaks
/// (fig. 3 shades high asymmetry in blue).
const ASYMMETRY_RAMP: [RGBColor; 4] = [
    RGBColor(228, 228, 228),
    RGBColor(150, 190, 235),
    RGBColor(40, 90, 200),
    RGBColor(10, 20, 110),
];

/// Distortion in the symmetry space: red for the lowest (the symmetries, fig. 5), through
/// yellow, to blue for the highest.
const DISTORTION_RAMP: [RGBColor; 5] = [
    RGBColor(200, 20, 20),
    RGBColor(245, 150, 30),
    RGBColor(250, 235, 120),
    RGBColor(150, 200, 230),
    RGBColor(40, 70, 170),
];

/// The colour of `value` on the evenly spaced `ramp` over [`low`, `high`] (clamped).
fn ramp_colour(ramp: &DerivedColorMap<RGBColor>, value: f64, low: f64, high: f64) -> [u8; 3] {
    let high = if high > low { high } else { low + 1.0 };
    let RGBColor(r, g, b) = ramp.get_color_normalized(value.clamp(low, high), low, high);
    [r, g, b]
}

/// One colour of the asymmetry ramp for `value` on the scale [0, `max`] (clamped).
pub fn asymmetry_colour(value: f64, max: f64) -> [u8; 3] {
    ramp_colour(&DerivedColorMap::new(&ASYMMETRY_RAMP), value, 0.0, max)
}

/// One colour of the distortion ramp for `value` on the scale [`min`, `max`] (clamped).
pub fn distortion_colour(value: f64, min: f64, max: f64) -> [u8; 3] {
    ramp_colour(&DerivedColorMap::new(&DISTORTION_RAMP), value, min, max)
}

/// The heat map of a local asymmetry (eq. 8): one colour per vertex, scaled to `max` (the
/// global asymmetry, or a shared scale when several maps are compared).
pub fn asymmetry_colours(per_vertex: &[f64], max: f64) -> Vec<[u8; 3]> {
    let ramp = DerivedColorMap::new(&ASYMMETRY_RAMP);
    per_vertex
        .iter()
        .map(|&a| ramp_colour(&ramp, a, 0.0, max))
        .collect()
}

/// Colours invariant under the map f (fig. 1): channel k of vertex v is
/// d(v, a_k) + d(f(v), a_k) for three anchor samples a_k, scaled to [40, 255]. The sum is
/// unchanged when v is replaced by f(v) wherever f is an involution (f(f(v)) = v, as for
/// reflections), so v and its partner get one colour; the anchors are the first three of
/// `samples` (the farthest-point order spreads them over the shape). The identity gives a
/// plain distance colouring.
pub fn symmetric_part_colours(
    embedding: &DiffusionEmbedding,
    triangles: &[[u32; 3]],
    samples: &[u32],
    vertex_images: &[SurfacePoint],
) -> Result<Vec<[u8; 3]>, ReportError> {
    let n = embedding.len();
    if samples.len() < 3 || samples.iter().any(|&s| s as usize >= n) {
        return Err(ReportError::BadInput(format!(
            "symmetric colours need 3 anchor samples among the {n} vertices, got {:?}",
            &samples[..samples.len().min(3)]
        )));
    }
    if vertex_images.len() != n
        || vertex_images
            .iter()
            .any(|p| p.face as usize >= triangles.len())
    {
        return Err(ReportError::BadInput(format!(
            "symmetric colours need one image (a point of the {} triangles) per vertex: {} for {n}",
            triangles.len(),
            vertex_images.len()
        )));
    }
    let anchors: Vec<&[f64]> = samples[..3].iter().map(|&a| embedding.vertex(a)).collect();
    let distance = |x: &[f64], y: &[f64]| -> f64 {
        x.iter()
            .zip(y)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt()
    };
    let fields: Vec<[f64; 3]> = (0..n)
        .map(|v| {
            let own = embedding.vertex(v as u32);
            let imaged = embedding.point(&vertex_images[v], triangles);
            std::array::from_fn(|k| distance(own, anchors[k]) + distance(&imaged, anchors[k]))
        })
        .collect();
    let top: [f64; 3] = std::array::from_fn(|k| {
        fields
            .iter()
            .map(|f| f[k])
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE)
    });
    Ok(fields
        .iter()
        .map(|f| std::array::from_fn(|k| (40.0 + 215.0 * (f[k] / top[k]).clamp(0.0, 1.0)) as u8))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn ramps_run_from_their_first_to_their_last_colour() {
        assert_eq!(asymmetry_colour(0.0, 1.0), [228, 228, 228]);
        assert_eq!(asymmetry_colour(5.0, 1.0), [10, 20, 110]);
        assert_eq!(distortion_colour(0.1, 0.1, 0.9), [200, 20, 20]);
        assert_eq!(distortion_colour(0.9, 0.1, 0.9), [40, 70, 170]);
    }

    #[test]
    fn partners_under_an_involution_share_a_colour() {
        // Four vertices on a line, mirrored: 0 ↔ 3, 1 ↔ 2. Embedding coordinates symmetric
        // about the middle make the swap an exact isometry.
        let values = [0.0, 1.0, 2.0];
        let vectors = Mat::from_fn(4, 3, |v, i| match i {
            0 => 1.0,
            1 => [-1.5, -0.5, 0.5, 1.5][v],
            _ => [1.0, -1.0, -1.0, 1.0][v],
        });
        let embedding = DiffusionEmbedding::from_parts(
            &values,
            vectors.as_ref(),
            &diffsym_distance::DiffusionParams { times: vec![0.1] },
        )
        .unwrap();
        let triangles = [[0, 1, 2], [1, 2, 3]];
        let at = |v: u32| {
            let (face, slot) = match v {
                0 => (0, 0),
                1 => (0, 1),
                2 => (0, 2),
                _ => (1, 2),
            };
            let mut barycentric = [0.0; 3];
            barycentric[slot] = 1.0;
            SurfacePoint { face, barycentric }
        };
        let images = [at(3), at(2), at(1), at(0)];
        let colours = symmetric_part_colours(&embedding, &triangles, &[0, 1, 3], &images).unwrap();
        assert_eq!(colours[0], colours[3]);
        assert_eq!(colours[1], colours[2]);
        assert_ne!(colours[0], colours[1]);
    }
}
