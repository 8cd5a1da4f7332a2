//! [`DistanceCache`]: the distance stage's one front for both metrics.
//!
//! A row is the distance from one source vertex to every vertex. Rows are computed on
//! demand (diffusion: n short dot products; geodesic: one heat-method solve, batched when
//! several are asked for at once) and memoised, oldest evicted first, within a byte budget.
//! Vertex-pair distances go straight to the embedding for the diffusion metric and through
//! a memoised row for the geodesic one.

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;

use crate::{DiffusionEmbedding, HeatGeodesic, MetricKind};

/// Memory bound of the memoised rows.
#[derive(Debug, Clone, PartialEq)]
pub struct CacheParams {
    /// Bytes the memoised rows may take together (at least one row is always kept).
    pub memory_bytes: usize,
}

impl Default for CacheParams {
    fn default() -> Self {
        Self {
            memory_bytes: 256 << 20,
        }
    }
}

/// Counters of a cache's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Rows served from memory.
    pub hits: usize,
    /// Rows computed.
    pub misses: usize,
    /// Rows dropped to stay within the budget.
    pub evictions: usize,
    /// Vertex-pair distances answered.
    pub pair_queries: usize,
}

/// Symmetric distances among a set of points, row-major, zero diagonal.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceMatrix {
    size: usize,
    values: Vec<f64>,
}

impl DistanceMatrix {
    /// Builds a matrix from row-major values (`size × size`).
    pub fn from_values(size: usize, values: Vec<f64>) -> Self {
        assert_eq!(values.len(), size * size, "a distance matrix is square");
        Self { size, values }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.size
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.size == 0
    }

    /// `d(points[i], points[j])`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.values[i * self.size + j]
    }

    /// Distances from point i to every point.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.values[i * self.size..(i + 1) * self.size]
    }

    /// The largest entry (the diameter of the point set).
    pub fn max(&self) -> f64 {
        self.values.iter().cloned().fold(0.0, f64::max)
    }
}

/// A mesh's metric: what a cache measures with, and what [`DistanceCache::into_metric`]
/// hands on once the cache is done.
#[derive(Debug)]
pub enum Metric {
    /// The diffusion embedding (eq. 4).
    Diffusion(DiffusionEmbedding),
    /// Heat-method geodesics.
    Geodesic(Box<HeatGeodesic>),
}

/// Distances of one mesh in one metric, rows memoised within a memory bound.
#[derive(Debug)]
pub struct DistanceCache {
    backend: Metric,
    rows: HashMap<u32, Arc<[f64]>>,
    order: VecDeque<u32>,
    capacity_rows: usize,
    stats: CacheStats,
}

impl DistanceCache {
    /// A cache over the diffusion metric (eq. 4).
    pub fn diffusion(embedding: DiffusionEmbedding, params: &CacheParams) -> Self {
        let n = embedding.len();
        Self::with_backend(Metric::Diffusion(embedding), n, params)
    }

    /// A cache over heat-method geodesic distances.
    pub fn geodesic(geodesic: HeatGeodesic, params: &CacheParams) -> Self {
        let n = geodesic.len();
        Self::with_backend(Metric::Geodesic(Box::new(geodesic)), n, params)
    }

    fn with_backend(backend: Metric, n: usize, params: &CacheParams) -> Self {
        let row_bytes = (n * std::mem::size_of::<f64>()).max(1);
        Self {
            backend,
            rows: HashMap::new(),
            order: VecDeque::new(),
            capacity_rows: (params.memory_bytes / row_bytes).max(1),
            stats: CacheStats::default(),
        }
    }

    /// Which metric this is.
    pub fn kind(&self) -> MetricKind {
        match self.backend {
            Metric::Diffusion(_) => MetricKind::Diffusion,
            Metric::Geodesic(_) => MetricKind::Geodesic,
        }
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        match &self.backend {
            Metric::Diffusion(e) => e.len(),
            Metric::Geodesic(g) => g.len(),
        }
    }

    /// True when the mesh has no vertices.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The diffusion embedding, when this is the diffusion metric.
    pub fn embedding(&self) -> Option<&DiffusionEmbedding> {
        match &self.backend {
            Metric::Diffusion(e) => Some(e),
            Metric::Geodesic(_) => None,
        }
    }

    /// The metric itself, the memoised rows dropped: for a later stage that measures with it
    /// (GMDS) after the cache is done.
    pub fn into_metric(self) -> Metric {
        self.backend
    }

    /// True when [`DistanceCache::distance`] is cheap without rows (the diffusion metric),
    /// so algorithms may query pairs freely instead of asking for rows.
    pub fn has_direct_pairs(&self) -> bool {
        matches!(self.backend, Metric::Diffusion(_))
    }

    /// How many rows the memory bound holds.
    pub fn capacity_rows(&self) -> usize {
        self.capacity_rows
    }

    /// Counters so far.
    pub fn stats(&self) -> CacheStats {
        self.stats
    }

    /// Distance between two vertices. Diffusion: direct; geodesic: from a memoised row of
    /// either vertex, else the row of `a` is computed and kept.
    pub fn distance(&mut self, a: u32, b: u32) -> f64 {
        self.stats.pair_queries += 1;
        if let Metric::Diffusion(e) = &self.backend {
            return e.distance(a, b);
        }
        if let Some(row) = self.rows.get(&a) {
            return row[b as usize];
        }
        if let Some(row) = self.rows.get(&b) {
            return row[a as usize];
        }
        self.row(a)[b as usize]
    }

    /// Distances from `source` to every vertex, memoised.
    pub fn row(&mut self, source: u32) -> Arc<[f64]> {
        self.rows(&[source]).pop().expect("one row per source")
    }

    /// Rows of several sources, in order; the missing ones are computed together (one block
    /// of heat-method solves for the geodesic metric).
    pub fn rows(&mut self, sources: &[u32]) -> Vec<Arc<[f64]>> {
        let mut missing: Vec<u32> = sources
            .iter()
            .copied()
            .filter(|s| !self.rows.contains_key(s))
            .collect();
        missing.sort_unstable();
        missing.dedup();
        self.stats.hits += sources.len() - missing.len();
        self.stats.misses += missing.len();
        let computed: Vec<Arc<[f64]>> = match &self.backend {
            Metric::Diffusion(e) => missing
                .iter()
                .map(|&s| {
                    let mut row = vec![0.0; e.len()];
                    e.row(s, &mut row);
                    Arc::from(row)
                })
                .collect(),
            Metric::Geodesic(g) => g.distances(&missing).into_iter().map(Arc::from).collect(),
        };
        let mut fresh: HashMap<u32, Arc<[f64]>> = missing.iter().copied().zip(computed).collect();
        let out: Vec<Arc<[f64]>> = sources
            .iter()
            .map(|s| {
                self.rows
                    .get(s)
                    .or_else(|| fresh.get(s))
                    .cloned()
                    .expect("every source has a row")
            })
            .collect();
        for s in missing {
            let row = fresh.remove(&s).expect("computed");
            self.insert(s, row);
        }
        out
    }

    /// All pairwise distances among `points` (the dense sample set the matcher and the search
    /// work on). Diffusion: direct; geodesic: the points' rows, computed in blocks.
    pub fn matrix(&mut self, points: &[u32]) -> DistanceMatrix {
        let n = points.len();
        let mut values = vec![0.0; n * n];
        if let Metric::Diffusion(e) = &self.backend {
            for i in 0..n {
                for j in i + 1..n {
                    let d = e.distance(points[i], points[j]);
                    values[i * n + j] = d;
                    values[j * n + i] = d;
                }
            }
        } else {
            let block = 64;
            for (b, chunk) in points.chunks(block).enumerate() {
                let rows = self.rows(chunk);
                for (k, row) in rows.iter().enumerate() {
                    let i = b * block + k;
                    for (j, &p) in points.iter().enumerate() {
                        values[i * n + j] = row[p as usize];
                    }
                }
            }
            // Heat-method rows are not exactly symmetric; the matrix is made so.
            for i in 0..n {
                values[i * n + i] = 0.0;
                for j in i + 1..n {
                    let d = 0.5 * (values[i * n + j] + values[j * n + i]);
                    values[i * n + j] = d;
                    values[j * n + i] = d;
                }
            }
        }
        DistanceMatrix { size: n, values }
    }

    fn insert(&mut self, source: u32, row: Arc<[f64]>) {
        while self.rows.len() >= self.capacity_rows {
            let Some(oldest) = self.order.pop_front() else {
                break;
            };
            self.rows.remove(&oldest);
            self.stats.evictions += 1;
        }
        self.rows.insert(source, row);
        self.order.push_back(source);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DiffusionParams;
    use faer::Mat;

    fn cache(memory_bytes: usize) -> DistanceCache {
        let values = [0.0, 1.0, 2.0];
        let vectors = Mat::from_fn(5, 3, |i, j| if j == 0 { 1.0 } else { (i * j) as f64 });
        let e = DiffusionEmbedding::from_parts(
            &values,
            vectors.as_ref(),
            &DiffusionParams { times: vec![0.1] },
        )
        .unwrap();
        DistanceCache::diffusion(e, &CacheParams { memory_bytes })
    }

    #[test]
    fn rows_are_memoised_within_the_bound() {
        let mut c = cache(2 * 5 * 8);
        assert_eq!(c.capacity_rows(), 2);
        let r0 = c.row(0);
        assert_eq!(r0[0], 0.0);
        assert!((r0[3] - c.distance(0, 3)).abs() < 1e-15);
        c.row(0);
        assert_eq!(c.stats().hits, 1);
        c.rows(&[1, 2, 1]);
        let s = c.stats();
        assert_eq!((s.misses, s.evictions), (3, 1));
        // Row 0 was the oldest and is gone; asking again recomputes it.
        c.row(0);
        assert_eq!(c.stats().misses, 4);
    }
}
