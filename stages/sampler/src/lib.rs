//! Sampler stage of diffsym: farthest point sampling in the chosen metric (paper sec. 5).
//!
//! Farthest point sampling adds, one at a time, the vertex farthest from the samples so far;
//! after j samples the set is an r-covering and r-separated for r = the distance of sample
//! j + 1 (2-optimal). As the paper prescribes, the sampling is restarted from the second
//! sample, since the first (an arbitrary start vertex) may occlude a better one. A prefix of
//! a farthest point sequence is itself a farthest point sampling, so one run gives both sets:
//! the dense set (about 1,000-2,000 points, for the matcher and GMDS) and its first few
//! points, the sparse representatives (about 8-16, for the search).
//!
//! With the diffusion metric, pair distances are cheap and the triangle inequality prunes
//! almost all of them: a vertex v owned by sample c cannot move to a new sample s when
//! d(s, c) ≥ 2 d(v, c), and a whole cell is skipped when d(s, c) ≥ 2 × its radius. The
//! geodesic metric computes one row per sample instead.

#![warn(missing_docs)]

use diffsym_distance::DistanceCache;

/// Sizes and start of the sampling; `Default` is the project's standard.
#[derive(Debug, Clone, PartialEq)]
pub struct SamplingParams {
    /// Points of the dense set (capped at the vertex count).
    pub dense: usize,
    /// Representatives: the first `sparse` dense points (at most `dense`).
    pub sparse: usize,
    /// Vertex the first, discarded, sequence starts from.
    pub start: u32,
}

impl Default for SamplingParams {
    fn default() -> Self {
        Self {
            dense: 1000,
            sparse: 10,
            start: 0,
        }
    }
}

/// Why a sampling could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SamplingError {
    /// Sizes or masses that do not fit the mesh.
    #[error("invalid sampling: {0}")]
    BadParams(String),
}

/// A farthest point sampling of a mesh: the dense set in sampling order, its first `sparse`
/// points being the representatives, with covering radii and the Voronoi cells.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampling {
    /// Sampled vertices in farthest-point order (after the restart).
    pub points: Vec<u32>,
    /// How many leading points are the sparse representatives.
    pub sparse: usize,
    /// Covering radius of the whole dense set: every vertex lies within it of a sample.
    pub dense_radius: f64,
    /// Covering radius of the representatives alone.
    pub sparse_radius: f64,
    /// For every vertex, the index (into `points`) of its nearest sample.
    pub nearest: Vec<u32>,
    /// For every vertex, its distance to that sample.
    pub distance_to_nearest: Vec<f64>,
    /// For every sample, the area (mass, summing to 1) of the vertices nearest to it.
    pub cell_area: Vec<f64>,
}

impl Sampling {
    /// The representatives: the first `sparse` points.
    pub fn representatives(&self) -> &[u32] {
        &self.points[..self.sparse]
    }
}

/// Farthest point sampling in `cache`'s metric, restarted from the second sample (sec. 5).
/// `mass` gives each vertex's area (the lumped mass), used for the cell areas.
pub fn farthest_point_sampling(
    cache: &mut DistanceCache,
    mass: &[f64],
    params: &SamplingParams,
) -> Result<Sampling, SamplingError> {
    let n = cache.len();
    if mass.len() != n || n == 0 {
        return Err(SamplingError::BadParams(format!(
            "{} masses for {n} vertices",
            mass.len()
        )));
    }
    if params.start as usize >= n || params.dense == 0 || params.sparse == 0 {
        return Err(SamplingError::BadParams(format!(
            "{params:?} on {n} vertices"
        )));
    }
    let dense = params.dense.min(n);
    let sparse = params.sparse.min(dense);
    // The discarded first sequence: its second point is the farthest from the start.
    let first = cache.row(params.start);
    let second = argmax(&first) as u32;
    let run = if cache.has_direct_pairs() {
        pruned(cache, second, dense)
    } else {
        by_rows(cache, second, dense)
    };
    let mut cell_area = vec![0.0; dense];
    for (v, &c) in run.owner.iter().enumerate() {
        cell_area[c as usize] += mass[v];
    }
    let sparse_radius = run.radii.get(sparse).copied().unwrap_or(0.0);
    let dense_radius = run.mind.iter().cloned().fold(0.0, f64::max);
    tracing::debug!(
        metric = %cache.kind(),
        dense,
        sparse,
        dense_radius,
        sparse_radius,
        distance_evaluations = run.evaluations,
        "farthest point sampling"
    );
    Ok(Sampling {
        points: run.points,
        sparse,
        dense_radius,
        sparse_radius,
        nearest: run.owner,
        distance_to_nearest: run.mind,
        cell_area,
    })
}

/// What one farthest point run produced.
struct Run {
    points: Vec<u32>,
    owner: Vec<u32>,
    mind: Vec<f64>,
    /// radii[j]: the covering radius of the first j points (the distance of point j).
    radii: Vec<f64>,
    evaluations: usize,
}

/// Sampling with one full row per sample (geodesic metric).
fn by_rows(cache: &mut DistanceCache, start: u32, count: usize) -> Run {
    let n = cache.len();
    let mut mind = vec![f64::INFINITY; n];
    let mut owner = vec![0u32; n];
    let mut points = Vec::with_capacity(count);
    let mut radii = vec![f64::INFINITY];
    let mut next = start;
    for j in 0..count {
        points.push(next);
        let row = cache.row(next);
        for v in 0..n {
            if row[v] < mind[v] {
                mind[v] = row[v];
                owner[v] = j as u32;
            }
        }
        let far = argmax(&mind);
        radii.push(mind[far]);
        next = far as u32;
    }
    Run {
        points,
        owner,
        mind,
        radii,
        evaluations: count * n,
    }
}

/// Sampling with triangle-inequality pruning over Voronoi cells (diffusion metric).
fn pruned(cache: &mut DistanceCache, start: u32, count: usize) -> Run {
    let n = cache.len();
    let first = cache.row(start);
    let mut mind: Vec<f64> = first.to_vec();
    let mut owner = vec![0u32; n];
    let mut cells: Vec<Vec<u32>> = vec![(0..n as u32).collect()];
    // Per cell: its farthest member and that member's distance.
    let mut far: Vec<(u32, f64)> = vec![farthest(&cells[0], &mind)];
    let mut points = vec![start];
    let mut radii = vec![f64::INFINITY];
    let mut evaluations = n;
    while points.len() < count {
        let (next, radius) = far
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.1.total_cmp(&b.1.1).then(b.0.cmp(&a.0)))
            .map(|(_, f)| *f)
            .expect("at least one cell");
        radii.push(radius);
        if radius <= 0.0 {
            break;
        }
        let index = points.len() as u32;
        points.push(next);
        let mut moved = Vec::new();
        for c in 0..cells.len() {
            let dsc = cache.distance(next, points[c]);
            evaluations += 1;
            if dsc >= 2.0 * far[c].1 {
                continue;
            }
            let mut kept = Vec::with_capacity(cells[c].len());
            for &v in &cells[c] {
                if dsc >= 2.0 * mind[v as usize] {
                    kept.push(v);
                    continue;
                }
                let d = cache.distance(next, v);
                evaluations += 1;
                if d < mind[v as usize] {
                    mind[v as usize] = d;
                    owner[v as usize] = index;
                    moved.push(v);
                } else {
                    kept.push(v);
                }
            }
            if kept.len() != cells[c].len() {
                far[c] = farthest(&kept, &mind);
                cells[c] = kept;
            }
        }
        far.push(farthest(&moved, &mind));
        cells.push(moved);
    }
    let last = far.iter().map(|f| f.1).fold(0.0, f64::max);
    if radii.len() == points.len() {
        radii.push(last);
    }
    Run {
        points,
        owner,
        mind,
        radii,
        evaluations,
    }
}

/// The member with the largest distance (first on ties), or (0, 0) for an empty cell.
fn farthest(members: &[u32], mind: &[f64]) -> (u32, f64) {
    members.iter().fold((0, 0.0), |best, &v| {
        if mind[v as usize] > best.1 {
            (v, mind[v as usize])
        } else {
            best
        }
    })
}

/// Index of the largest value (first on ties).
fn argmax(values: &[f64]) -> usize {
    values
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |best, (i, &v)| {
            if v > best.1 { (i, v) } else { best }
        })
        .0
}

#[cfg(test)]
mod tests {
    use super::*;
    use diffsym_distance::{
        CacheParams, DiffusionEmbedding, DiffusionParams, HeatGeodesic, HeatParams,
    };
    use faer::Par;

    fn sphere() -> (
        Vec<[f64; 3]>,
        Vec<[u32; 3]>,
        diffsym_laplacian::Operators,
        diffsym_eigensolver::Eigenbasis,
    ) {
        let (positions, triangles) = diffsym_loader::procedural::icosphere(3);
        let operators = diffsym_laplacian::assemble(&positions, &triangles).unwrap();
        let basis = diffsym_eigensolver::solve(
            &operators,
            &diffsym_eigensolver::EigenParams {
                count: 50,
                ..Default::default()
            },
            Par::Seq,
        )
        .unwrap();
        (positions, triangles, operators, basis)
    }

    /// Exhaustive reference: plain farthest point sampling from the same start.
    fn reference(cache: &mut DistanceCache, start: u32, count: usize) -> Vec<u32> {
        let n = cache.len();
        let mut mind = vec![f64::INFINITY; n];
        let mut points = vec![];
        let mut next = start;
        for _ in 0..count {
            points.push(next);
            for (v, m) in mind.iter_mut().enumerate() {
                *m = m.min(cache.distance(next, v as u32));
            }
            next = argmax(&mind) as u32;
        }
        points
    }

    #[test]
    fn pruned_sampling_equals_the_exhaustive_one_and_covers() {
        let (_, _, operators, basis) = sphere();
        let embedding =
            DiffusionEmbedding::new(&basis, &DiffusionParams { times: vec![0.01] }).unwrap();
        let mut cache = DistanceCache::diffusion(embedding, &CacheParams::default());
        let params = SamplingParams {
            dense: 120,
            sparse: 8,
            start: 3,
        };
        let s = farthest_point_sampling(&mut cache, &operators.mass, &params).unwrap();
        let second = argmax(&cache.row(3)) as u32;
        assert_eq!(s.points, reference(&mut cache, second, 120));
        assert_eq!(s.representatives(), &s.points[..8]);
        let area: f64 = s.cell_area.iter().sum();
        assert!((area - 1.0).abs() < 1e-12);
        // Covering and separation (2-optimality).
        for v in 0..cache.len() as u32 {
            let nearest = s
                .points
                .iter()
                .map(|&p| cache.distance(p, v))
                .fold(f64::INFINITY, f64::min);
            assert!(nearest <= s.dense_radius + 1e-12);
            assert!((nearest - s.distance_to_nearest[v as usize]).abs() < 1e-12);
        }
        for (i, &a) in s.points.iter().enumerate() {
            for &b in &s.points[i + 1..] {
                assert!(cache.distance(a, b) >= s.dense_radius - 1e-12);
            }
        }
        assert!(s.sparse_radius >= s.dense_radius);
    }

    #[test]
    fn geodesic_sampling_spreads_representatives_over_the_sphere() {
        let (positions, triangles, operators, _) = sphere();
        let geodesic = HeatGeodesic::new(
            &positions,
            &triangles,
            &operators,
            &HeatParams::default(),
            Par::Seq,
        )
        .unwrap();
        let mut cache = DistanceCache::geodesic(geodesic, &CacheParams::default());
        let s = farthest_point_sampling(
            &mut cache,
            &operators.mass,
            &SamplingParams {
                dense: 60,
                sparse: 6,
                start: 0,
            },
        )
        .unwrap();
        // Six points on a sphere spread like an octahedron: the second is antipodal to the first.
        let (a, b) = (
            positions[s.points[0] as usize],
            positions[s.points[1] as usize],
        );
        let cos = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        assert!(cos < -0.99, "second sample not antipodal: cos {cos}");
        // An octahedron covers the sphere with radius acos(1/√3) (to a face centre); on the
        // unit-area sphere that is 0.269.
        let octahedron = (1.0 / 3f64.sqrt()).acos() / (4.0 * std::f64::consts::PI).sqrt();
        assert!(
            s.sparse_radius < 1.2 * octahedron && s.sparse_radius > 0.8 * octahedron,
            "{}",
            s.sparse_radius
        );
    }
}
