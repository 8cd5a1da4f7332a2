//! Local asymmetry (eq. 8): how much a dense map f distorts the metric at each vertex,
//! asym(v) = max_j |d(v, x_j) − d(f(v), f(x_j))| over the dense samples x_j, and the global
//! asymmetry, its maximum over the vertices: the distortion of eq. 6 over the pairs
//! (vertex, sample).
//!
//! Distances are diffusion distances (eq. 4) between surface points, exact for the truncated
//! sum (Ψ is linear inside a triangle). Values are relative to a normaliser the caller passes;
//! the search ranks by distortions relative to the diameter of its representatives, so the
//! pipeline passes [`sample_diameter`] of the representatives and the numbers read on the
//! same scale as the search's distortions.
//!
//! Cost: two dense products (vertices × samples × embedding dimension) through faer's matrix
//! multiplication, in blocks of vertices so memory stays a few tens of MB; d² = |a|² + |b|² −
//! 2a·b, except for nearby points, where cancellation would cost digits and the difference
//! is summed directly (measured against the definition: agreement to 1e-9 of the
//! normaliser).

use diffsym_distance::{DiffusionEmbedding, SurfacePoint};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::ReportError;

/// Vertices per block of the products: 2,048 × 1,000 samples × 8 B = 16 MB per Gram block.
const BLOCK: usize = 2048;

/// A dense map as the reporter reads it: the dense samples, their images, every vertex's
/// image, on the cleaned mesh whose triangles the surface points index.
#[derive(Debug, Clone, Copy)]
pub struct MapImages<'a> {
    /// Triangles of the cleaned mesh (surface points index them).
    pub triangles: &'a [[u32; 3]],
    /// The dense samples x_j (vertices), in the sampler's order.
    pub samples: &'a [u32],
    /// f(x_j) for each sample, as surface points.
    pub sample_images: &'a [SurfacePoint],
    /// f(v) for every vertex v, as surface points.
    pub vertex_images: &'a [SurfacePoint],
}

/// Local asymmetry of one dense map (eq. 8) and its maximum.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalAsymmetry {
    /// asym(v) / normaliser for every vertex (eq. 8, the maximum over the samples).
    pub per_vertex: Vec<f64>,
    /// √(mean over the samples of |d(v, x_j) − d(f(v), f(x_j))|²) / normaliser: the L2 form
    /// (as the search ranks and GMDS refines), which a few badly matched samples cannot
    /// dominate the way they dominate the maximum.
    pub per_vertex_rms: Vec<f64>,
    /// max_v asym(v) / normaliser: the global asymmetry, equal to the distortion (eq. 6)
    /// over the pairs (vertex, sample).
    pub global: f64,
    /// The vertex where the maximum is reached.
    pub worst_vertex: u32,
    /// The normaliser the values are divided by (a distance).
    pub normaliser: f64,
}

/// The largest distance between two of `vertices` (eq. 4): the search's normaliser when
/// `vertices` are its representatives.
pub fn sample_diameter(embedding: &DiffusionEmbedding, vertices: &[u32]) -> f64 {
    vertices
        .iter()
        .enumerate()
        .flat_map(|(i, &a)| vertices[i + 1..].iter().map(move |&b| (a, b)))
        .map(|(a, b)| embedding.distance(a, b))
        .fold(0.0, f64::max)
}

/// Local asymmetry of the dense map `map` (eq. 8) under the metric of `embedding`, divided by
/// `normaliser` (see the module docs). `par` is the thread budget of the matrix products.
pub fn local_asymmetry(
    embedding: &DiffusionEmbedding,
    map: MapImages<'_>,
    normaliser: f64,
    par: Par,
) -> Result<LocalAsymmetry, ReportError> {
    let n = embedding.len();
    let m = map.samples.len();
    validate(embedding, map, normaliser)?;
    let start = std::time::Instant::now();
    let dim = embedding.dimension();
    let point = |p: &SurfacePoint| embedding.point(p, map.triangles);
    let samples = rows_to_mat(m, dim, |j| embedding.vertex(map.samples[j]).to_vec());
    let images = rows_to_mat(m, dim, |j| point(&map.sample_images[j]));
    let sample_norms = squared_norms(&samples);
    let image_norms = squared_norms(&images);
    let mut per_vertex = vec![0.0; n];
    let mut per_vertex_rms = vec![0.0; n];
    // Sample by vertex, so that one vertex's products with every sample lie in one column
    // (faer is column-major): read along a row they were a cache line apart each.
    let mut near = Mat::<f64>::zeros(m, BLOCK.min(n));
    let mut far = Mat::<f64>::zeros(m, BLOCK.min(n));
    let (mut d_near, mut d_far) = (vec![0.0; m], vec![0.0; m]);
    for first in (0..n).step_by(BLOCK) {
        let rows = BLOCK.min(n - first);
        let own = rows_to_mat(rows, dim, |i| embedding.vertex((first + i) as u32).to_vec());
        let imaged = rows_to_mat(rows, dim, |i| point(&map.vertex_images[first + i]));
        let (own_norms, imaged_norms) = (squared_norms(&own), squared_norms(&imaged));
        let mut near = near.as_mut().subcols_mut(0, rows);
        let mut far = far.as_mut().subcols_mut(0, rows);
        matmul(
            near.as_mut(),
            Accum::Replace,
            samples.as_ref(),
            own.transpose(),
            1.0,
            par,
        );
        matmul(
            far.as_mut(),
            Accum::Replace,
            images.as_ref(),
            imaged.transpose(),
            1.0,
            par,
        );
        let block = per_vertex[first..first + rows]
            .iter_mut()
            .zip(&mut per_vertex_rms[first..first + rows]);
        for (i, (value, rms)) in block.enumerate() {
            distances_from_gram(
                own_norms[i],
                &sample_norms,
                column(near.as_ref(), i),
                &mut d_near,
                |j| exact_distance(&own, i, &samples, j),
            );
            distances_from_gram(
                imaged_norms[i],
                &image_norms,
                column(far.as_ref(), i),
                &mut d_far,
                |j| exact_distance(&imaged, i, &images, j),
            );
            let (worst, squares) = worst_and_squares(&d_near, &d_far);
            *value = worst / normaliser;
            *rms = (squares / m as f64).sqrt() / normaliser;
        }
    }
    let (worst_vertex, global) =
        per_vertex
            .iter()
            .copied()
            .enumerate()
            .fold(
                (0, 0.0),
                |best, (v, a)| if a > best.1 { (v, a) } else { best },
            );
    tracing::debug!(
        vertices = n,
        samples = m,
        dimension = dim,
        global,
        worst_vertex,
        seconds = start.elapsed().as_secs_f64(),
        "local asymmetry"
    );
    Ok(LocalAsymmetry {
        per_vertex,
        per_vertex_rms,
        global,
        worst_vertex: worst_vertex as u32,
        normaliser,
    })
}

/// Checks lengths, indices and the normaliser before any work.
fn validate(
    embedding: &DiffusionEmbedding,
    map: MapImages<'_>,
    normaliser: f64,
) -> Result<(), ReportError> {
    let n = embedding.len();
    if !(normaliser > 0.0 && normaliser.is_finite()) {
        return Err(ReportError::BadInput(format!(
            "asymmetry normaliser must be positive and finite, got {normaliser}"
        )));
    }
    if map.samples.is_empty() || map.samples.len() != map.sample_images.len() {
        return Err(ReportError::BadInput(format!(
            "{} dense samples but {} sample images (need equal, at least one)",
            map.samples.len(),
            map.sample_images.len()
        )));
    }
    if map.vertex_images.len() != n {
        return Err(ReportError::BadInput(format!(
            "{} vertex images for an embedding of {n} vertices",
            map.vertex_images.len()
        )));
    }
    if let Some(&s) = map.samples.iter().find(|&&s| s as usize >= n) {
        return Err(ReportError::BadInput(format!(
            "dense sample {s} is not a vertex (mesh has {n})"
        )));
    }
    let faces = map.triangles.len();
    if let Some(t) = map
        .triangles
        .iter()
        .position(|t| t.iter().any(|&c| c as usize >= n))
    {
        return Err(ReportError::BadInput(format!(
            "triangle {t} names a vertex beyond the {n} of the embedding"
        )));
    }
    let bad_point =
        |p: &SurfacePoint| p.face as usize >= faces || p.barycentric.iter().any(|w| !w.is_finite());
    if let Some(i) = map.sample_images.iter().position(bad_point) {
        return Err(ReportError::BadInput(format!(
            "image of dense sample {i} is not a point of the {faces} triangles"
        )));
    }
    if let Some(v) = map.vertex_images.iter().position(bad_point) {
        return Err(ReportError::BadInput(format!(
            "image of vertex {v} is not a point of the {faces} triangles"
        )));
    }
    Ok(())
}

/// A rows × dim matrix whose row i is `row(i)`.
fn rows_to_mat(rows: usize, dim: usize, row: impl Fn(usize) -> Vec<f64>) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(rows, dim);
    for i in 0..rows {
        for (c, value) in row(i).into_iter().enumerate() {
            out[(i, c)] = value;
        }
    }
    out
}

/// Column `i` of `m` as a slice.
fn column(m: MatRef<'_, f64>, i: usize) -> &[f64] {
    m.col(i)
        .try_as_col_major()
        .expect("the columns of an owned matrix and of its column blocks are contiguous")
        .as_slice()
}

/// |a − b_j| into `out[j]` from |a|², every |b_j|² and every a·b_j; where cancellation would
/// leave fewer than about ten digits (|a − b_j|² below 1e-6 of |a|² + |b_j|², i.e. nearby
/// points) it is `exact(j)`. All square roots first, in one loop the compiler vectorises,
/// then the few exact ones: a branch per entry kept them one at a time.
fn distances_from_gram(
    a: f64,
    b: &[f64],
    ab: &[f64],
    out: &mut [f64],
    exact: impl Fn(usize) -> f64,
) {
    for ((d, &b), &ab) in out.iter_mut().zip(b).zip(ab) {
        *d = (a + b - 2.0 * ab).max(0.0).sqrt();
    }
    for (j, (d, &b)) in out.iter_mut().zip(b).enumerate() {
        if *d * *d < 1e-6 * (a + b) {
            *d = exact(j);
        }
    }
}

/// max_j |x_j − y_j| and Σ_j (x_j − y_j)², each over four interleaved lanes.
fn worst_and_squares(x: &[f64], y: &[f64]) -> (f64, f64) {
    let (x_chunks, x_tail) = x.as_chunks::<4>();
    let (y_chunks, y_tail) = y.as_chunks::<4>();
    let (mut worst, mut squares) = ([0.0f64; 4], [0.0; 4]);
    for (x, y) in x_chunks.iter().zip(y_chunks) {
        for l in 0..4 {
            let d = x[l] - y[l];
            worst[l] = worst[l].max(d.abs());
            squares[l] += d * d;
        }
    }
    for (x, y) in x_tail.iter().zip(y_tail) {
        let d = x - y;
        worst[0] = worst[0].max(d.abs());
        squares[0] += d * d;
    }
    (
        worst[0].max(worst[1]).max(worst[2].max(worst[3])),
        (squares[0] + squares[1]) + (squares[2] + squares[3]),
    )
}

/// |row i of x − row j of y|, summed directly.
fn exact_distance(x: &Mat<f64>, i: usize, y: &Mat<f64>, j: usize) -> f64 {
    (0..x.ncols())
        .map(|c| (x[(i, c)] - y[(j, c)]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// |row|² of every row.
fn squared_norms(m: &Mat<f64>) -> Vec<f64> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|c| m[(i, c)] * m[(i, c)]).sum())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsym_distance::DiffusionParams;

    /// A synthetic embedding: n vertices, k eigenpairs with pseudo-random vectors.
    fn embedding(n: usize, k: usize) -> DiffusionEmbedding {
        let values: Vec<f64> = (0..k).map(|i| 4.0 * i as f64).collect();
        let vectors = Mat::from_fn(n, k, |v, i| {
            if i == 0 {
                1.0
            } else {
                ((v * 7919 + i * 104_729) % 1000) as f64 / 500.0 - 1.0
            }
        });
        DiffusionEmbedding::from_parts(&values, vectors.as_ref(), &DiffusionParams::default())
            .unwrap()
    }

    /// Triangles (v, v+1, v+2) over n vertices.
    fn strip(n: usize) -> Vec<[u32; 3]> {
        (0..n as u32 - 2).map(|v| [v, v + 1, v + 2]).collect()
    }

    fn corner(v: u32, triangles: &[[u32; 3]]) -> SurfacePoint {
        let face = triangles
            .iter()
            .position(|t| t[0] == v)
            .unwrap_or(triangles.len() - 1);
        let mut barycentric = [0.0; 3];
        let slot = triangles[face].iter().position(|&c| c == v).unwrap();
        barycentric[slot] = 1.0;
        SurfacePoint {
            face: face as u32,
            barycentric,
        }
    }

    #[test]
    fn identity_map_has_zero_asymmetry() {
        let n = 3000; // more than one block
        let e = embedding(n, 30);
        let triangles = strip(n);
        let samples: Vec<u32> = (0..n as u32).step_by(37).collect();
        let sample_images: Vec<_> = samples.iter().map(|&s| corner(s, &triangles)).collect();
        let vertex_images: Vec<_> = (0..n as u32).map(|v| corner(v, &triangles)).collect();
        let map = MapImages {
            triangles: &triangles,
            samples: &samples,
            sample_images: &sample_images,
            vertex_images: &vertex_images,
        };
        let a = local_asymmetry(&e, map, sample_diameter(&e, &samples), Par::Seq).unwrap();
        assert_eq!(a.per_vertex.len(), n);
        assert!(a.global < 1e-12, "identity asymmetry {}", a.global);
    }

    #[test]
    fn matches_the_definition_on_a_random_map() {
        let n = 200;
        let e = embedding(n, 20);
        let triangles = strip(n);
        let samples: Vec<u32> = (0..n as u32).step_by(9).collect();
        let point = |i: usize| SurfacePoint {
            face: ((i * 31) % triangles.len()) as u32,
            barycentric: [0.2, 0.3, 0.5],
        };
        let sample_images: Vec<_> = (0..samples.len()).map(|j| point(j + 500)).collect();
        let vertex_images: Vec<_> = (0..n).map(point).collect();
        let map = MapImages {
            triangles: &triangles,
            samples: &samples,
            sample_images: &sample_images,
            vertex_images: &vertex_images,
        };
        let a = local_asymmetry(&e, map, 2.0, Par::Seq).unwrap();
        for (v, image) in vertex_images.iter().enumerate() {
            let direct = samples
                .iter()
                .zip(&sample_images)
                .map(|(&x, fx)| {
                    let own = e.distance_between_points(
                        &corner(v as u32, &triangles),
                        &corner(x, &triangles),
                        &triangles,
                    );
                    let imaged = e.distance_between_points(image, fx, &triangles);
                    (own - imaged).abs()
                })
                .fold(0.0, f64::max)
                / 2.0;
            assert!(
                (a.per_vertex[v] - direct).abs() < 1e-9,
                "vertex {v}: {} vs {direct}",
                a.per_vertex[v]
            );
        }
        let max = a.per_vertex.iter().copied().fold(0.0, f64::max);
        assert_eq!(a.global, max);
        assert_eq!(a.per_vertex[a.worst_vertex as usize], max);
    }

    #[test]
    fn rejects_mismatched_inputs() {
        let e = embedding(10, 5);
        let triangles = strip(10);
        let samples = [0u32, 3];
        let images = [corner(0, &triangles)];
        let map = MapImages {
            triangles: &triangles,
            samples: &samples,
            sample_images: &images,
            vertex_images: &[],
        };
        assert!(matches!(
            local_asymmetry(&e, map, 1.0, Par::Seq),
            Err(ReportError::BadInput(_))
        ));
    }
}
