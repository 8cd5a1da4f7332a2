//! Spectral views of a candidate symmetry, from the Laplace-Beltrami eigenbasis: how far a
//! map is from a functional isometry ([`functional_residual`]), and candidate maps of a
//! reflection read off the eigenfunctions' signs ([`sign_flip_maps`], after Ovsjanikov et
//! al. 2008), which the search ranks beside its own (see [`crate::search`]).

use diffsym_distance::DistanceMatrix;
use diffsym_sampler::Sampling;
use faer::{Mat, MatRef};

/// Why a spectral computation could not run.
#[derive(Debug, thiserror::Error)]
pub enum SpectralError {
    /// Inputs of different lengths, or indices outside the eigenbasis.
    #[error("invalid spectral input: {0}")]
    BadInput(String),
}

/// Eigenfunctions (after the constant one) on which [`functional_residual`] is measured to
/// screen candidate maps. Measured on the 27 shared meshes, each mesh's best 8 candidates
/// refined in full and the one with the lowest residual kept (TOSCA / kids median d_C of the
/// kept map; the search's first: 0.0215 / 0.0905): on 20 eigenfunctions 0.0165 / 0.0599, on 50
/// 0.0165 / 0.0599 with one TOSCA mesh more above 0.05, on all 99 0.0189 / 0.0701. Past the
/// first few dozen the eigenfunctions of a posed or glued shape are no longer each other's
/// images, so more of them only add noise.
pub const RESIDUAL_EIGENFUNCTIONS: usize = 20;

/// How far a map is from a functional isometry: the relative residual
/// ‖W^½(Φ(f(x)) − Φ(x) C)‖² / ‖W^½ Φ(f(x))‖² of the best orthogonal C on eigenfunctions
/// 1..=`size` (the constant one left out), over the points `points` with images `images`
/// (vertices) and weights `weights` (their cells' areas). A near-isometry's functional map on
/// an A-orthonormal basis is orthogonal, so the true symmetry scores near 0; a map that leaves
/// part of the shape in place or folds it scores high. Closed form: with M = Xᵀ W Y and σ its
/// singular values, the residual is (‖X‖² + ‖Y‖² − 2 Σσ) / ‖Y‖² (orthogonal Procrustes).
pub fn functional_residual(
    eigenvectors: MatRef<'_, f64>,
    points: &[u32],
    images: &[u32],
    weights: &[f64],
    size: usize,
) -> Result<f64, SpectralError> {
    let vertices = eigenvectors.nrows();
    if points.len() != images.len() || points.len() != weights.len() {
        return Err(SpectralError::BadInput(format!(
            "{} points, {} images and {} weights",
            points.len(),
            images.len(),
            weights.len()
        )));
    }
    if let Some(&v) = points
        .iter()
        .chain(images)
        .find(|&&v| v as usize >= vertices)
    {
        return Err(SpectralError::BadInput(format!(
            "vertex {v} outside the eigenbasis's {vertices} rows"
        )));
    }
    let size = size.min(eigenvectors.ncols().saturating_sub(1));
    if size == 0 || points.is_empty() {
        return Err(SpectralError::BadInput(
            "a functional residual needs points and a non-constant eigenfunction".into(),
        ));
    }
    let rows = |at: &[u32]| {
        Mat::<f64>::from_fn(at.len(), size, |i, j| {
            weights[i].max(0.0).sqrt() * eigenvectors[(at[i] as usize, j + 1)]
        })
    };
    let (x, y) = (rows(points), rows(images));
    let cross = x.transpose() * &y;
    let sigma: f64 = cross
        .singular_values()
        .map_err(|e| SpectralError::BadInput(format!("functional residual SVD failed: {e:?}")))?
        .iter()
        .sum();
    let (xx, yy) = (x.squared_norm_l2(), y.squared_norm_l2());
    Ok(((xx + yy - 2.0 * sigma) / yy.max(f64::MIN_POSITIVE)).max(0.0))
}

/// Parameters of the sign-flip candidates; `Default` is the project's measured choice.
#[derive(Debug, Clone, PartialEq)]
pub struct SignFlipParams {
    /// Eigenfunctions (after the constant one) whose signs are flipped: 2^m − 1 sign patterns.
    pub eigenfunctions: usize,
    /// Candidates kept, those with the lowest functional residual; 0: none.
    pub kept: usize,
}

impl Default for SignFlipParams {
    fn default() -> Self {
        Self {
            eigenfunctions: 6,
            kept: 4,
        }
    }
}

/// Candidate dense maps of the intrinsic reflection from the eigenfunctions' signs: a
/// reflection of a shape with simple eigenvalues sends each eigenfunction to ± itself
/// (Ovsjanikov et al. 2008), so for each sign pattern S of the first `eigenfunctions` ones,
/// every dense sample x goes to the sample whose values are nearest S·φ(x). Patterns whose
/// map keeps most samples near themselves (the identity's basin, as the search defines it)
/// are dropped; the `kept` with the lowest [`functional_residual`] on
/// [`RESIDUAL_EIGENFUNCTIONS`] come back, lowest first, each a map from dense sample to
/// dense sample. Why: on posed meshes the histogram candidates miss a limb's partner
/// (horse1, centaur2: the reflection is not among the search's maps), while a sign pattern
/// reads the whole map at once; where glue mixes the eigenfunctions, the search's own maps
/// remain. `eigenvectors` is the A-orthonormal basis (n × k).
pub fn sign_flip_maps(
    eigenvectors: MatRef<'_, f64>,
    sampling: &Sampling,
    distances: &DistanceMatrix,
    identity_radius: f64,
    identity_fraction: f64,
    params: &SignFlipParams,
) -> Result<Vec<Vec<u32>>, SpectralError> {
    let n = sampling.points.len();
    let m = params
        .eigenfunctions
        .min(eigenvectors.ncols().saturating_sub(1))
        .min(16);
    if params.kept == 0 || m == 0 || n == 0 {
        return Ok(Vec::new());
    }
    if distances.len() != n || sampling.cell_area.len() != n {
        return Err(SpectralError::BadInput(format!(
            "{n} samples but {} distances and {} cell areas",
            distances.len(),
            sampling.cell_area.len()
        )));
    }
    if let Some(&v) = sampling
        .points
        .iter()
        .find(|&&v| v as usize >= eigenvectors.nrows())
    {
        return Err(SpectralError::BadInput(format!(
            "sample vertex {v} outside the eigenbasis's {} rows",
            eigenvectors.nrows()
        )));
    }
    // The samples' values, contiguous per sample.
    let values: Vec<f64> = (0..n)
        .flat_map(|i| (1..=m).map(move |j| eigenvectors[(sampling.points[i] as usize, j)]))
        .collect();
    let row = |i: usize| &values[i * m..(i + 1) * m];
    let radius = identity_radius * sampling.dense_radius;
    let mut scored: Vec<(f64, u32, Vec<u32>)> = Vec::new();
    let index = ColumnRows::new(&values, m);
    let mut target = vec![0.0; m];
    let mut scratch = Vec::new();
    for signs in 1u32..(1 << m) {
        let mut map = Vec::with_capacity(n);
        for i in 0..n {
            for (j, t) in target.iter_mut().enumerate() {
                let v = row(i)[j];
                *t = if signs >> j & 1 == 1 { -v } else { v };
            }
            map.push(index.nearest(&target, &mut scratch));
        }
        let stationary = (0..n)
            .filter(|&i| distances.get(i, map[i] as usize) <= radius)
            .count();
        if stationary as f64 > identity_fraction * n as f64 {
            continue;
        }
        let images: Vec<u32> = map.iter().map(|&q| sampling.points[q as usize]).collect();
        let residual = functional_residual(
            eigenvectors,
            &sampling.points,
            &images,
            &sampling.cell_area,
            RESIDUAL_EIGENFUNCTIONS,
        )?;
        scored.push((residual, signs, map));
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    tracing::debug!(
        patterns = (1u32 << m) - 1,
        admissible = scored.len(),
        best = ?scored.first().map(|s| (s.1, s.0)),
        "sign-flip candidates"
    );
    Ok(scored
        .into_iter()
        .take(params.kept)
        .map(|(_, _, map)| map)
        .collect())
}

/// Rows of `m` values stored column by column, for exact nearest-row queries by a full scan
/// that the compiler vectorises: one pass per column over all rows, adding (value − target)²
/// in column order (the same sum, bit for bit, as a row-by-row scan). A sign pattern far from
/// any symmetry has no near row, so pruned scans (sorted keys, trees) measure most rows
/// anyway; the plain scan is about ten times faster than a pruned scalar one here.
struct ColumnRows {
    /// Column j is `columns[j * rows..(j + 1) * rows]`.
    columns: Vec<f64>,
    rows: usize,
    m: usize,
}

impl ColumnRows {
    fn new(values: &[f64], m: usize) -> Self {
        let rows = values.len() / m.max(1);
        let columns = (0..m)
            .flat_map(|j| (0..rows).map(move |r| values[r * m + j]))
            .collect();
        Self { columns, rows, m }
    }

    /// The row nearest `target` (squared Euclidean), the lowest index among equals: the
    /// same row a scan over all of them finds. `scratch` holds the distances (any length).
    fn nearest(&self, target: &[f64], scratch: &mut Vec<f64>) -> u32 {
        scratch.clear();
        scratch.resize(self.rows, 0.0);
        for (j, &t) in target.iter().enumerate().take(self.m) {
            let column = &self.columns[j * self.rows..(j + 1) * self.rows];
            for (d, &c) in scratch.iter_mut().zip(column) {
                let e = c - t;
                *d += e * e;
            }
        }
        let mut best = (f64::INFINITY, u32::MAX);
        for (r, &d) in scratch.iter().enumerate() {
            if d < best.0 {
                best = (d, r as u32);
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_rows_find_the_rows_a_full_scan_finds() {
        // A fixed pseudo-random cloud with repeated rows (ties) and repeated first values.
        let m = 4;
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        let mut values: Vec<f64> = (0..500 * m).map(|_| next()).collect();
        values.copy_within(0..m, 7 * m);
        values[20 * m] = values[30 * m];
        let index = ColumnRows::new(&values, m);
        let mut scratch = Vec::new();
        for q in 0..300 {
            let target: Vec<f64> = if q < 100 {
                values[q * m..(q + 1) * m].to_vec()
            } else {
                (0..m).map(|_| 1.5 * next()).collect()
            };
            let full = (0..500u32)
                .map(|r| {
                    let row = &values[r as usize * m..(r as usize + 1) * m];
                    let d: f64 = row
                        .iter()
                        .zip(&target)
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                    (d, r)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                .unwrap()
                .1;
            assert_eq!(index.nearest(&target, &mut scratch), full, "query {q}");
        }
    }
}
