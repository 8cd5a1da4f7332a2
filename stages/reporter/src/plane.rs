//! The extrinsic reflection plane of a reflection (fig. 4): matched pairs (x, f(x)) of a
//! mirror-symmetric shape have their midpoints on the mirror, so the plane through the
//! midpoints' centroid whose normal is their direction of least variance (PCA) is the
//! mirror; the pairs' distance from exact mirror images under it says how extrinsic the
//! symmetry is; against ground truth, the angle to the plane of the true pairs.

use faer::{Mat, Side};

use crate::ReportError;

/// A plane {x : normal · x = offset} fitted to matched pairs, in the positions' units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflectionPlane {
    /// Unit normal; its largest-magnitude component is positive (a deterministic sign).
    pub normal: [f64; 3],
    /// Signed distance of the plane from the origin along `normal`.
    pub offset: f64,
    /// √(mean over pairs of |mirror(x) − f(x)|²): zero for exact mirror images.
    pub rms_mirror_distance: f64,
    /// Pairs the plane was fitted to.
    pub pairs: usize,
}

impl ReflectionPlane {
    /// The mirror image of `p` under the plane.
    pub fn mirror(&self, p: [f64; 3]) -> [f64; 3] {
        let distance = dot(self.normal, p) - self.offset;
        std::array::from_fn(|a| p[a] - 2.0 * distance * self.normal[a])
    }
}

/// Fits the reflection plane to the midpoints of `pairs` (vertex, image vertex) of
/// `positions` by PCA (fig. 4) and measures the pairs' RMS distance from mirror images.
pub fn fit_reflection_plane(
    positions: &[[f64; 3]],
    pairs: &[(u32, u32)],
) -> Result<ReflectionPlane, ReportError> {
    let n = positions.len();
    if let Some(&(a, b)) = pairs
        .iter()
        .find(|&&(a, b)| a as usize >= n || b as usize >= n)
    {
        return Err(ReportError::BadInput(format!(
            "pair ({a}, {b}) names a vertex beyond the {n} positions"
        )));
    }
    if pairs.len() < 3 {
        return Err(ReportError::Degenerate(format!(
            "a plane needs at least 3 matched pairs, got {}",
            pairs.len()
        )));
    }
    let midpoints: Vec<[f64; 3]> = pairs
        .iter()
        .map(|&(a, b)| {
            let (p, q) = (positions[a as usize], positions[b as usize]);
            std::array::from_fn(|k| 0.5 * (p[k] + q[k]))
        })
        .collect();
    let count = midpoints.len() as f64;
    let centroid: [f64; 3] =
        std::array::from_fn(|k| midpoints.iter().map(|m| m[k]).sum::<f64>() / count);
    let covariance = Mat::from_fn(3, 3, |r, c| {
        midpoints
            .iter()
            .map(|m| (m[r] - centroid[r]) * (m[c] - centroid[c]))
            .sum::<f64>()
            / count
    });
    let eigen = covariance
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| ReportError::Eigen("the reflection plane's 3 × 3 covariance"))?;
    let spread = eigen.S().column_vector();
    // Midpoints along a line (or a point) leave the normal undetermined.
    if spread[1] <= 1e-12 * spread[2].max(f64::MIN_POSITIVE) {
        return Err(ReportError::Degenerate(format!(
            "the {} midpoints are collinear: no unique plane",
            pairs.len()
        )));
    }
    let u = eigen.U();
    let mut normal = [u[(0, 0)], u[(1, 0)], u[(2, 0)]];
    let length = dot(normal, normal).sqrt();
    let largest = (0..3)
        .max_by(|&a, &b| normal[a].abs().total_cmp(&normal[b].abs()))
        .unwrap_or(0);
    let sign = if normal[largest] < 0.0 { -1.0 } else { 1.0 };
    normal = normal.map(|x| sign * x / length);
    let mut plane = ReflectionPlane {
        normal,
        offset: dot(normal, centroid),
        rms_mirror_distance: 0.0,
        pairs: pairs.len(),
    };
    let squared: f64 = pairs
        .iter()
        .map(|&(a, b)| {
            let m = plane.mirror(positions[a as usize]);
            let q = positions[b as usize];
            (0..3).map(|k| (m[k] - q[k]).powi(2)).sum::<f64>()
        })
        .sum();
    plane.rms_mirror_distance = (squared / count).sqrt();
    Ok(plane)
}

/// The angle between two planes in degrees, in [0, 90] (normals' signs do not matter):
/// how far a predicted mirror is from the true one.
pub fn plane_angle_degrees(a: &ReflectionPlane, b: &ReflectionPlane) -> f64 {
    // atan2 of |a × b| and |a · b| keeps full precision near 0° (acos loses half the digits).
    let [x, y, z] = cross(a.normal, b.normal);
    (x * x + y * y + z * z)
        .sqrt()
        .atan2(dot(a.normal, b.normal).abs())
        .to_degrees()
}

/// The angle in degrees between the plane fitted to `pairs` (source, image) and the plane
/// fitted to the same sources mapped by `truth` (`truth[v]`: the true partner of vertex v,
/// one entry per position): a predicted mirror against the true one (fig. 4). Sources the
/// truth gives no partner are left out of both fits, so both see the same points.
pub fn angle_to_true_plane(
    positions: &[[f64; 3]],
    pairs: &[(u32, u32)],
    truth: &[Option<u32>],
) -> Result<f64, ReportError> {
    if truth.len() != positions.len() {
        return Err(ReportError::BadInput(format!(
            "ground truth for {} vertices, {} positions",
            truth.len(),
            positions.len()
        )));
    }
    let mut predicted = Vec::with_capacity(pairs.len());
    let mut true_pairs = Vec::with_capacity(pairs.len());
    for &(source, image) in pairs {
        if let Some(&Some(partner)) = truth.get(source as usize) {
            predicted.push((source, image));
            true_pairs.push((source, partner));
        }
    }
    let predicted = fit_reflection_plane(positions, &predicted)?;
    let true_plane = fit_reflection_plane(positions, &true_pairs)?;
    Ok(plane_angle_degrees(&predicted, &true_plane))
}

/// a × b.
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// a · b.
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on one side of the plane n·x = d, their exact mirrors, and the pairs both ways.
    fn mirrored(normal: [f64; 3], offset: f64) -> (Vec<[f64; 3]>, Vec<(u32, u32)>) {
        let truth = ReflectionPlane {
            normal,
            offset,
            rms_mirror_distance: 0.0,
            pairs: 0,
        };
        let mut positions = Vec::new();
        for i in 0..40 {
            let t = i as f64;
            positions.push([
                (t * 0.37).sin() * 3.0 + 1.0,
                (t * 0.91).cos() * 2.0 - 0.5,
                (t * 0.13).sin() * 4.0,
            ]);
        }
        let originals = positions.len() as u32;
        for i in 0..originals as usize {
            let m = truth.mirror(positions[i]);
            positions.push(m);
        }
        let pairs = (0..originals)
            .flat_map(|i| [(i, i + originals), (i + originals, i)])
            .collect();
        (positions, pairs)
    }

    #[test]
    fn recovers_a_known_plane_from_exact_mirrors() {
        let raw: [f64; 3] = [0.3, -0.8, 0.52];
        let length = raw[0] * raw[0] + raw[1] * raw[1] + raw[2] * raw[2];
        let normal = raw.map(|x| x / length.sqrt());
        let (positions, pairs) = mirrored(normal, 1.7);
        let plane = fit_reflection_plane(&positions, &pairs).unwrap();
        let truth = ReflectionPlane {
            normal,
            offset: 1.7,
            rms_mirror_distance: 0.0,
            pairs: 0,
        };
        let angle = plane_angle_degrees(&plane, &truth).to_radians();
        assert!(angle < 1e-9, "angle {angle} rad");
        let signed = dot(plane.normal, normal).signum();
        assert!(
            (plane.offset - signed * 1.7).abs() < 1e-9,
            "offset {}",
            plane.offset
        );
        assert!(
            plane.rms_mirror_distance < 1e-9,
            "rms {}",
            plane.rms_mirror_distance
        );
        assert_eq!(plane.pairs, 80);
        // The deterministic sign: the largest component (|−0.8|) made positive.
        assert!(plane.normal[1] > 0.0);
    }

    #[test]
    fn rms_measures_how_far_pairs_are_from_mirrors() {
        let (mut positions, pairs) = mirrored([1.0, 0.0, 0.0], 0.0);
        // Shift every mirrored point by 0.1 along y: the midpoints stay in a plane x = 0
        // (shifted by 0.05 in y), and each pair is 0.1 from a mirror image.
        for p in positions.iter_mut().skip(40) {
            p[1] += 0.1;
        }
        let plane = fit_reflection_plane(&positions, &pairs).unwrap();
        assert!((plane.normal[0] - 1.0).abs() < 1e-12);
        assert!((plane.rms_mirror_distance - 0.1).abs() < 1e-9);
    }

    #[test]
    fn angle_between_perpendicular_planes_is_ninety_degrees() {
        let a = ReflectionPlane {
            normal: [1.0, 0.0, 0.0],
            offset: 0.0,
            rms_mirror_distance: 0.0,
            pairs: 3,
        };
        let b = ReflectionPlane {
            normal: [0.0, -1.0, 0.0],
            ..a
        };
        assert!((plane_angle_degrees(&a, &b) - 90.0).abs() < 1e-12);
        assert!(plane_angle_degrees(&a, &a) < 1e-6);
    }

    #[test]
    fn a_tilted_prediction_is_measured_against_the_truths_plane_on_the_same_sources() {
        let (positions, truth_pairs) = mirrored([1.0, 0.0, 0.0], 0.5);
        let n = positions.len();
        let mut truth = vec![None; n];
        for &(a, b) in &truth_pairs {
            truth[a as usize] = Some(b);
        }
        // Exact mirrors under the truth's own plane: 0°.
        assert!(angle_to_true_plane(&positions, &truth_pairs, &truth).unwrap() < 1e-9);
        // A prediction that is a reflection in a plane tilted by 3° about z: the angle
        // measured is that tilt (the truth's plane is x = 0.5 on the same sources).
        let tilt = 3.0f64.to_radians();
        let tilted = ReflectionPlane {
            normal: [tilt.cos(), tilt.sin(), 0.0],
            offset: 0.5,
            rms_mirror_distance: 0.0,
            pairs: 0,
        };
        let mut extended = positions.clone();
        let mut predicted = Vec::new();
        for (v, &p) in positions.iter().enumerate() {
            extended.push(tilted.mirror(p));
            predicted.push((v as u32, (n + v) as u32));
        }
        truth.resize(extended.len(), None);
        let angle = angle_to_true_plane(&extended, &predicted, &truth).unwrap();
        assert!((angle - 3.0).abs() < 1e-6, "{angle}°");
        // Without partners there is nothing to fit; a truth of the wrong length is refused.
        let none = vec![None; extended.len()];
        assert!(matches!(
            angle_to_true_plane(&extended, &predicted, &none),
            Err(ReportError::Degenerate(_))
        ));
        assert!(matches!(
            angle_to_true_plane(&extended, &predicted, &truth[..n]),
            Err(ReportError::BadInput(_))
        ));
    }

    #[test]
    fn collinear_midpoints_are_degenerate() {
        let positions: Vec<[f64; 3]> = (0..6).map(|i| [i as f64, 0.0, 0.0]).collect();
        let pairs = [(0, 1), (2, 3), (4, 5)];
        assert!(matches!(
            fit_reflection_plane(&positions, &pairs),
            Err(ReportError::Degenerate(_))
        ));
        assert!(matches!(
            fit_reflection_plane(&positions, &[(0, 9), (1, 2), (3, 4)]),
            Err(ReportError::BadInput(_))
        ));
    }
}
