//! Classical multidimensional scaling (Torgerson): points in R² whose Euclidean distances
//! best match a distance matrix in the least-squares sense of the double-centred Gram
//! matrix. The symmetry space (sec. 3.3, fig. 5-6) is drawn from it: the maps' pairwise
//! distances (eq. 9) embedded in the plane.

use faer::{Mat, MatRef, Side};

use crate::ReportError;

/// A distance matrix embedded in R² by classical MDS.
#[derive(Debug, Clone, PartialEq)]
pub struct MdsEmbedding {
    /// One point per row of the distance matrix. Each axis's sign is fixed (its
    /// largest-magnitude coordinate positive), so reruns draw the same picture.
    pub coordinates: Vec<[f64; 2]>,
    /// The two largest eigenvalues of B = −½ J D⁽²⁾ J, in decreasing order.
    pub eigenvalues: [f64; 2],
    /// Their share of the positive eigenvalues' sum: 1 when the distances are exactly
    /// Euclidean in the plane, less the more the space needs other dimensions.
    pub captured: f64,
}

/// Classical MDS of the symmetric matrix `distances` (m × m, zero diagonal) into R².
pub fn classical_mds(distances: MatRef<'_, f64>) -> Result<MdsEmbedding, ReportError> {
    let m = distances.nrows();
    if distances.ncols() != m || m < 2 {
        return Err(ReportError::BadInput(format!(
            "MDS needs a square matrix of at least 2 × 2, got {} × {}",
            m,
            distances.ncols()
        )));
    }
    let scale = (0..m)
        .flat_map(|i| (0..m).map(move |j| (i, j)))
        .map(|(i, j)| distances[(i, j)].abs())
        .fold(0.0, f64::max);
    for i in 0..m {
        for j in 0..m {
            let (a, b) = (distances[(i, j)], distances[(j, i)]);
            if !a.is_finite() || (a - b).abs() > 1e-9 * scale.max(1.0) {
                return Err(ReportError::BadInput(format!(
                    "MDS distances must be finite and symmetric: d[{i}][{j}] = {a}, d[{j}][{i}] = {b}"
                )));
            }
        }
    }
    let squared = Mat::from_fn(m, m, |i, j| distances[(i, j)].powi(2));
    let row_means: Vec<f64> = (0..m)
        .map(|i| (0..m).map(|j| squared[(i, j)]).sum::<f64>() / m as f64)
        .collect();
    let total_mean = row_means.iter().sum::<f64>() / m as f64;
    let gram = Mat::from_fn(m, m, |i, j| {
        -0.5 * (squared[(i, j)] - row_means[i] - row_means[j] + total_mean)
    });
    let eigen = gram
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| ReportError::Eigen("classical MDS"))?;
    let values = eigen.S().column_vector();
    let vectors = eigen.U();
    let positive: f64 = (0..m).map(|i| values[i].max(0.0)).sum();
    let kept = [m - 1, m - 2];
    let mut coordinates = vec![[0.0; 2]; m];
    for (axis, &column) in kept.iter().enumerate() {
        let stretch = values[column].max(0.0).sqrt();
        let largest = (0..m)
            .max_by(|&a, &b| {
                vectors[(a, column)]
                    .abs()
                    .total_cmp(&vectors[(b, column)].abs())
            })
            .unwrap_or(0);
        let sign = if vectors[(largest, column)] < 0.0 {
            -1.0
        } else {
            1.0
        };
        for (i, point) in coordinates.iter_mut().enumerate() {
            point[axis] = sign * stretch * vectors[(i, column)];
        }
    }
    let eigenvalues = [values[m - 1], values[m - 2]];
    Ok(MdsEmbedding {
        coordinates,
        eigenvalues,
        captured: if positive > 0.0 {
            (eigenvalues[0].max(0.0) + eigenvalues[1].max(0.0)) / positive
        } else {
            0.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distance_matrix(points: &[[f64; 2]]) -> Mat<f64> {
        Mat::from_fn(points.len(), points.len(), |i, j| {
            let (p, q) = (points[i], points[j]);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
        })
    }

    #[test]
    fn recovers_a_planar_configuration_up_to_rigid_motion() {
        let points: Vec<[f64; 2]> = (0..25)
            .map(|i| {
                let t = i as f64;
                [3.0 * (t * 0.7).cos() + 0.1 * t, (t * 1.3).sin() - 2.0]
            })
            .collect();
        let d = distance_matrix(&points);
        let mds = classical_mds(d.as_ref()).unwrap();
        // Rigid motion keeps every distance: compare the embedded distances with the input.
        let e = distance_matrix(&mds.coordinates);
        let worst = (0..25)
            .flat_map(|i| (0..25).map(move |j| (i, j)))
            .map(|(i, j)| (d[(i, j)] - e[(i, j)]).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "largest distance error {worst}");
        assert!(
            (mds.captured - 1.0).abs() < 1e-9,
            "captured {}",
            mds.captured
        );
        // Centred at the origin.
        let cx: f64 = mds.coordinates.iter().map(|p| p[0]).sum::<f64>() / 25.0;
        let cy: f64 = mds.coordinates.iter().map(|p| p[1]).sum::<f64>() / 25.0;
        assert!(cx.abs() < 1e-9 && cy.abs() < 1e-9);
    }

    #[test]
    fn non_planar_distances_capture_less_than_all() {
        // The four corners of a regular tetrahedron (all distances 1) need three dimensions.
        let d = Mat::from_fn(4, 4, |i, j| if i == j { 0.0 } else { 1.0 });
        let mds = classical_mds(d.as_ref()).unwrap();
        assert!(
            (mds.captured - 2.0 / 3.0).abs() < 1e-9,
            "captured {}",
            mds.captured
        );
    }

    #[test]
    fn rejects_asymmetric_matrices() {
        let mut d = Mat::from_fn(3, 3, |i, j| (i as f64 - j as f64).abs());
        d[(0, 2)] = 5.0;
        assert!(matches!(
            classical_mds(d.as_ref()),
            Err(ReportError::BadInput(_))
        ));
    }
}
