//! The diffusion embedding and distance (paper eq. 3-4).
//!
//! d_t²(x, y) = Σ_{i≥1} e^{-2λ_i t} (φ_i(x) − φ_i(y))² = ‖Ψ_t(x) − Ψ_t(y)‖², so one vector
//! Ψ_t(x) ∈ R^{k−1} per vertex turns every distance into a short dot product. φ is linear
//! inside a triangle, hence so is Ψ_t, and the distance between two surface points is exact
//! for the truncated sum. The sum stops at the basis size k; the weight of the first dropped
//! term relative to the first kept one, e^{-2λ_k t}, is reported as the truncation weight.
//!
//! Several times: the embeddings are concatenated, each scaled by its root-mean-square
//! distance, d² = Σ_s d_{t_s}² / (S · E\[d_{t_s}²\]) with E\[d_t²\] = 2 Σ_{i≥1} e^{-2λ_i t} (the
//! mean of d_t² over pairs of points drawn by area, for A-orthonormal φ). Each scale then
//! weighs the same and the result is still a Euclidean, hence true, metric. A single time
//! is eq. 4 unscaled.

use diffsym_eigensolver::Eigenbasis;
use faer::MatRef;

use crate::{DistanceError, SurfacePoint};

/// Terms of eq. 4 lighter than this (e^{-λ_i t}, relative to the first, ≈ 1) are dropped.
pub const NEGLIGIBLE: f64 = 1e-6;

/// Diffusion times of the embedding. `Default` is the project's measured choice (README,
/// "Coarse symmetries"): t = 0.005 (local, robust to glue: DESIGN.md §3), 0.05 and 0.2
/// (global: a small t alone saturates beyond a geodesic distance of about √(8t), 0.2 at
/// t = 0.005, so distances between far-apart representatives all look alike), as one
/// multi-scale metric. Measured against 0.002 for the local scale: the reflection ranked
/// first on 19 of the 27 shared meshes against 17.
#[derive(Debug, Clone, PartialEq)]
pub struct DiffusionParams {
    /// Diffusion times t, dimensionless (unit-area mesh); at least one, all positive.
    pub times: Vec<f64>,
}

impl Default for DiffusionParams {
    fn default() -> Self {
        Self {
            times: vec![0.005, 0.05, 0.2],
        }
    }
}

/// One diffusion time of an embedding and what truncating its sum costs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeScale {
    /// Diffusion time t.
    pub t: f64,
    /// Factor applied to this scale's coordinates (1 for a single time; otherwise
    /// 1/√(S · E\[d_t²\])).
    pub weight: f64,
    /// e^{-2λ_k t} for the largest eigenvalue λ_k in the basis: the weight of the first
    /// dropped term of eq. 4 (the first kept one weighs about 1).
    pub truncation_weight: f64,
    /// √E\[d_t²\] = √(2 Σ_{i≥1} e^{-2λ_i t}): the root-mean-square diffusion distance between
    /// two area-random points, unscaled.
    pub rms_distance: f64,
}

/// Ψ_t of every vertex, row-major, for one or several t (eq. 4).
#[derive(Debug, Clone)]
pub struct DiffusionEmbedding {
    coordinates: Vec<f64>,
    dimension: usize,
    vertices: usize,
    scales: Vec<TimeScale>,
    /// How many coordinates each scale holds, in the order of `scales` (coordinates are laid
    /// out scale by scale).
    scale_columns: Vec<usize>,
}

impl DiffusionEmbedding {
    /// Builds the embedding from an eigenbasis whose first pair is the constant one (λ₀ = 0,
    /// skipped as eq. 4 does).
    pub fn new(basis: &Eigenbasis, params: &DiffusionParams) -> Result<Self, DistanceError> {
        Self::from_parts(&basis.values, basis.vectors.as_ref(), params)
    }

    /// Builds the embedding from eigenvalues and A-orthonormal eigenvectors (n × k columns).
    pub fn from_parts(
        values: &[f64],
        vectors: MatRef<'_, f64>,
        params: &DiffusionParams,
    ) -> Result<Self, DistanceError> {
        let (n, k) = (vectors.nrows(), vectors.ncols());
        if k < 2 || values.len() != k {
            return Err(DistanceError::BadBasis {
                vectors: n,
                pairs: values.len().min(k),
                vertices: n,
            });
        }
        if params.times.is_empty() || params.times.iter().any(|t| !(*t > 0.0 && t.is_finite())) {
            return Err(DistanceError::BadParams(format!(
                "diffusion times must be positive and finite, got {:?}",
                params.times
            )));
        }
        let count = params.times.len();
        let largest = values[k - 1];
        let scales: Vec<TimeScale> = params
            .times
            .iter()
            .map(|&t| {
                let mean_square: f64 = values[1..].iter().map(|l| 2.0 * (-2.0 * l * t).exp()).sum();
                let weight = if count == 1 {
                    1.0
                } else {
                    1.0 / (count as f64 * mean_square).sqrt()
                };
                TimeScale {
                    t,
                    weight,
                    truncation_weight: (-2.0 * largest * t).exp(),
                    rms_distance: mean_square.sqrt(),
                }
            })
            .collect();
        // Coordinates (scale, eigenpair) with their factors; terms whose e^{-λ_i t} is below
        // NEGLIGIBLE are left out (at large t most are), which changes no distance by more
        // than that relative weight and keeps the dot products short.
        let per_scale: Vec<Vec<(usize, f64)>> = scales
            .iter()
            .map(|s| {
                (1..k)
                    .map(|i| (i, (-values[i] * s.t).exp()))
                    .filter(|&(i, decay)| i == 1 || decay >= NEGLIGIBLE)
                    .map(|(i, decay)| (i, s.weight * decay))
                    .collect()
            })
            .collect();
        let scale_columns: Vec<usize> = per_scale.iter().map(Vec::len).collect();
        let columns: Vec<(usize, f64)> = per_scale.into_iter().flatten().collect();
        let dimension = columns.len();
        let mut coordinates = vec![0.0; n * dimension];
        for (c, &(i, f)) in columns.iter().enumerate() {
            let column = vectors.col(i);
            for v in 0..n {
                coordinates[v * dimension + c] = f * column[v];
            }
        }
        for s in &scales {
            if s.truncation_weight > 0.05 {
                tracing::warn!(
                    t = s.t,
                    pairs = k,
                    truncation_weight = s.truncation_weight,
                    "diffusion sum truncated early: more eigenpairs are needed for this t"
                );
            }
        }
        tracing::debug!(vertices = n, dimension, times = ?params.times, "diffusion embedding");
        Ok(Self {
            coordinates,
            dimension,
            vertices: n,
            scales,
            scale_columns,
        })
    }

    /// The embedding of the smallest t alone, unscaled: Ψ_t of eq. 4 for that one time, as
    /// [`DiffusionEmbedding::new`] builds it from a single time. The local scale: a
    /// stretched palm changes d_t there, while larger t average it away over the body.
    pub fn finest_scale(&self) -> DiffusionEmbedding {
        let finest = (0..self.scales.len())
            .min_by(|&a, &b| self.scales[a].t.total_cmp(&self.scales[b].t))
            .expect("an embedding has at least one time");
        let start: usize = self.scale_columns[..finest].iter().sum();
        let width = self.scale_columns[finest];
        let scale = TimeScale {
            weight: 1.0,
            ..self.scales[finest]
        };
        let unscale = 1.0 / self.scales[finest].weight;
        let coordinates = self
            .coordinates
            .chunks_exact(self.dimension.max(1))
            .flat_map(|row| row[start..start + width].iter().map(move |c| c * unscale))
            .collect();
        DiffusionEmbedding {
            coordinates,
            dimension: width,
            vertices: self.vertices,
            scales: vec![scale],
            scale_columns: vec![width],
        }
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.vertices
    }

    /// True when the embedding has no vertices.
    pub fn is_empty(&self) -> bool {
        self.vertices == 0
    }

    /// Length of one embedded vector: (k − 1) per time, less the terms below [`NEGLIGIBLE`].
    pub fn dimension(&self) -> usize {
        self.dimension
    }

    /// The times, their scaling and truncation weights.
    pub fn scales(&self) -> &[TimeScale] {
        &self.scales
    }

    /// Ψ(v) of one vertex.
    pub fn vertex(&self, v: u32) -> &[f64] {
        let start = v as usize * self.dimension;
        &self.coordinates[start..start + self.dimension]
    }

    /// d(a, b) between two vertices (eq. 4).
    pub fn distance(&self, a: u32, b: u32) -> f64 {
        squared_distance(self.vertex(a), self.vertex(b)).sqrt()
    }

    /// d(source, v) for every vertex v, into `out` (length n).
    pub fn row(&self, source: u32, out: &mut [f64]) {
        let x = self.vertex(source);
        for (v, d) in out.iter_mut().enumerate() {
            *d = squared_distance(x, self.vertex(v as u32)).sqrt();
        }
    }

    /// Ψ at a surface point: the barycentric combination of its corners' Ψ (φ is linear in a
    /// triangle).
    pub fn point(&self, point: &SurfacePoint, triangles: &[[u32; 3]]) -> Vec<f64> {
        let corners = triangles[point.face as usize];
        let mut psi = vec![0.0; self.dimension];
        for (corner, weight) in corners.iter().zip(point.barycentric) {
            for (p, c) in psi.iter_mut().zip(self.vertex(*corner)) {
                *p += weight * c;
            }
        }
        psi
    }

    /// d(p, q) between two surface points, exact for the truncated sum.
    pub fn distance_between_points(
        &self,
        p: &SurfacePoint,
        q: &SurfacePoint,
        triangles: &[[u32; 3]],
    ) -> f64 {
        squared_distance(&self.point(p, triangles), &self.point(q, triangles)).sqrt()
    }
}

/// ‖x − y‖² of two equally long vectors (over the shorter, where they are not), summed in
/// four lanes: the embedding's distances and GMDS's downhill walks in the eigenbasis both
/// spend their time here.
pub fn squared_distance(x: &[f64], y: &[f64]) -> f64 {
    // Four accumulators let the compiler keep independent adds in flight.
    let mut acc = [0.0; 4];
    let (xc, xr) = x.as_chunks::<4>();
    let (yc, yr) = y.as_chunks::<4>();
    for (a, b) in xc.iter().zip(yc) {
        for l in 0..4 {
            let d = a[l] - b[l];
            acc[l] += d * d;
        }
    }
    let tail: f64 = xr.iter().zip(yr).map(|(a, b)| (a - b) * (a - b)).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// [`squared_distance`] of `x` and `y` where it is below `bound`, else `None`, stopping as
/// soon as the lanes' partial sums reach `bound`: they never exceed the full sum (each lane
/// only grows, and rounding keeps the order of sums), so what is kept is the same value to
/// the bit and what is dropped was no smaller. A walk that only needs the neighbours nearer
/// than its best skips most of a far one's coordinates.
pub fn squared_distance_below(x: &[f64], y: &[f64], bound: f64) -> Option<f64> {
    let mut acc = [0.0; 4];
    let (xc, xr) = x.as_chunks::<4>();
    let (yc, yr) = y.as_chunks::<4>();
    let (xb, xc_rest) = xc.as_chunks::<PARTIAL_CHECK>();
    let (yb, yc_rest) = yc.as_chunks::<PARTIAL_CHECK>();
    for (xs, ys) in xb.iter().zip(yb) {
        for (a, b) in xs.iter().zip(ys) {
            for l in 0..4 {
                let d = a[l] - b[l];
                acc[l] += d * d;
            }
        }
        if (acc[0] + acc[1]) + (acc[2] + acc[3]) >= bound {
            return None;
        }
    }
    for (a, b) in xc_rest.iter().zip(yc_rest) {
        for l in 0..4 {
            let d = a[l] - b[l];
            acc[l] += d * d;
        }
    }
    let tail: f64 = xr.iter().zip(yr).map(|(a, b)| (a - b) * (a - b)).sum();
    let d = (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail;
    (d < bound).then_some(d)
}

/// Chunks of four coordinates between two checks of [`squared_distance_below`]'s partial sum.
const PARTIAL_CHECK: usize = 4;

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    /// The early exit keeps exactly the distances below the bound, each the full sum to the
    /// bit, on lengths with and without a tail and bounds either side of the distance.
    #[test]
    fn a_bounded_distance_is_the_full_one_or_none() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for len in [0, 1, 3, 4, 15, 16, 17, 63, 64, 100, 101] {
            for _ in 0..50 {
                let x: Vec<f64> = (0..len).map(|_| next()).collect();
                let y: Vec<f64> = (0..len).map(|_| next() * 1e-3 + next()).collect();
                let full = squared_distance(&x, &y);
                for bound in [
                    0.0,
                    full * 0.5,
                    full,
                    full.next_up(),
                    full * 2.0,
                    f64::INFINITY,
                ] {
                    let below = squared_distance_below(&x, &y, bound);
                    let expected = (full < bound).then_some(full);
                    assert_eq!(
                        below.map(f64::to_bits),
                        expected.map(f64::to_bits),
                        "len {len}, bound {bound}"
                    );
                }
            }
        }
    }

    /// A 1-D chain's basis stand-in: eigenvectors as columns with chosen values.
    fn toy() -> (Vec<f64>, Mat<f64>) {
        let values = vec![0.0, 1.0, 4.0];
        let vectors = Mat::from_fn(3, 3, |i, j| match j {
            0 => 1.0,
            1 => i as f64 - 1.0,
            _ => [1.0, -2.0, 1.0][i],
        });
        (values, vectors)
    }

    #[test]
    fn distance_is_eq_4_on_a_toy_basis() {
        let (values, vectors) = toy();
        let t = 0.1;
        let e = DiffusionEmbedding::from_parts(
            &values,
            vectors.as_ref(),
            &DiffusionParams { times: vec![t] },
        )
        .unwrap();
        let expected = ((-2.0 * t).exp() * 4.0 + (-8.0 * t).exp() * 0.0).sqrt();
        assert!((e.distance(0, 2) - expected).abs() < 1e-14);
        let expected = ((-2.0 * t).exp() * 1.0 + (-8.0 * t).exp() * 9.0).sqrt();
        assert!((e.distance(0, 1) - expected).abs() < 1e-14);
        assert_eq!(e.distance(1, 1), 0.0);
        assert!((e.scales()[0].truncation_weight - (-8.0 * t).exp()).abs() < 1e-15);
        let mut row = vec![0.0; 3];
        e.row(0, &mut row);
        assert_eq!(row[1], e.distance(0, 1));
    }

    #[test]
    fn several_times_weigh_each_scale_by_its_rms_distance() {
        let (values, vectors) = toy();
        let times = vec![0.01, 0.5];
        let e = DiffusionEmbedding::from_parts(
            &values,
            vectors.as_ref(),
            &DiffusionParams {
                times: times.clone(),
            },
        )
        .unwrap();
        assert_eq!(e.dimension(), 4, "no term is negligible here");
        let far = DiffusionEmbedding::from_parts(
            &values,
            vectors.as_ref(),
            &DiffusionParams { times: vec![5.0] },
        )
        .unwrap();
        assert_eq!(
            far.dimension(),
            1,
            "e^{{-4 × 5}} is dropped, the first term never"
        );
        let mut expected = 0.0;
        for s in e.scales() {
            let single = DiffusionEmbedding::from_parts(
                &values,
                vectors.as_ref(),
                &DiffusionParams { times: vec![s.t] },
            )
            .unwrap();
            let d = single.distance(0, 1);
            expected += d * d / (2.0 * s.rms_distance * s.rms_distance);
        }
        assert!((e.distance(0, 1) - expected.sqrt()).abs() < 1e-14);
    }

    #[test]
    fn finest_scale_is_the_single_time_embedding_of_the_smallest_t() {
        let (values, vectors) = toy();
        // Unsorted, and the largest time has a dropped term, so the column ranges differ.
        let e = DiffusionEmbedding::from_parts(
            &values,
            vectors.as_ref(),
            &DiffusionParams {
                times: vec![5.0, 0.01, 0.5],
            },
        )
        .unwrap();
        let single = DiffusionEmbedding::from_parts(
            &values,
            vectors.as_ref(),
            &DiffusionParams { times: vec![0.01] },
        )
        .unwrap();
        let finest = e.finest_scale();
        assert_eq!(finest.dimension(), single.dimension());
        assert_eq!(finest.scales(), single.scales());
        for (a, b) in [(0, 1), (0, 2), (1, 2)] {
            assert!((finest.distance(a, b) - single.distance(a, b)).abs() < 1e-14);
        }
    }

    #[test]
    fn surface_points_interpolate_linearly() {
        let (values, vectors) = toy();
        let e = DiffusionEmbedding::from_parts(
            &values,
            vectors.as_ref(),
            &DiffusionParams { times: vec![0.1] },
        )
        .unwrap();
        let triangles = [[0, 1, 2]];
        let corner = SurfacePoint {
            face: 0,
            barycentric: [0.0, 1.0, 0.0],
        };
        let vertex0 = SurfacePoint {
            face: 0,
            barycentric: [1.0, 0.0, 0.0],
        };
        assert!(
            (e.distance_between_points(&vertex0, &corner, &triangles) - e.distance(0, 1)).abs()
                < 1e-14
        );
        // Halfway between vertices 0 and 2: Ψ is the mean, so the distance to each is half.
        let mid = SurfacePoint {
            face: 0,
            barycentric: [0.5, 0.0, 0.5],
        };
        let half = e.distance(0, 2) / 2.0;
        assert!((e.distance_between_points(&vertex0, &mid, &triangles) - half).abs() < 1e-14);
    }

    #[test]
    fn bad_times_are_rejected() {
        let (values, vectors) = toy();
        for times in [vec![], vec![0.0], vec![f64::NAN], vec![-1.0]] {
            assert!(
                DiffusionEmbedding::from_parts(
                    &values,
                    vectors.as_ref(),
                    &DiffusionParams { times }
                )
                .is_err()
            );
        }
    }
}
