//! Histogram matcher stage of diffsym (paper sec. 5.2, eq. 20-21): for every representative
//! point, the candidate images a symmetry may send it to.
//!
//! * Descriptor: per dense sample x, the area-weighted histogram of the distances d(x, y) ≤ ρ
//!   to the dense samples y, each weighted by the area of y's Voronoi cell (so the histogram
//!   does not depend on how densely a region happens to be sampled), kept as its cumulative
//!   sum. The Earth mover's distance between two 1-D histograms is the L1 distance between
//!   their cumulative sums (times the bin width).
//! * δ (eq. 20) is calibrated from the data: a quantile of the EMD between each dense sample
//!   and its nearest dense neighbour, times a factor.
//! * H_δ(x) (eq. 20) is split into ε-separated clusters (eq. 21): chains of samples at most
//!   ε apart, ε a multiple of the dense covering radius. Each cluster is one candidate image,
//!   represented by its member with the most similar histogram; a long chain is split into
//!   parts a few covering radii wide, each a candidate (measured on the demo figure: a chain
//!   from a point near the symmetry plane reaches its mirror image, and one image per chain
//!   made the reflection unreachable).
//! * Under topological noise the histograms near a glued contact change, so a representative
//!   may find its true partner just outside δ. Each representative therefore also keeps its
//!   `min_clusters` most similar clusters whatever δ says (measured: see the README).

#![warn(missing_docs)]

use diffsym_distance::DistanceMatrix;
use diffsym_sampler::Sampling;

/// Parameters of the matcher; `Default` is the project's measured choice.
#[derive(Debug, Clone, PartialEq)]
pub struct MatcherParams {
    /// Bins of each histogram.
    pub bins: usize,
    /// ρ, the ball radius of the histograms, as a fraction of the dense set's diameter.
    pub radius: f64,
    /// δ = `delta_factor` × the `delta_quantile` of nearest-neighbour EMDs.
    pub delta_factor: f64,
    /// Quantile of the nearest-neighbour EMDs that δ scales.
    pub delta_quantile: f64,
    /// ε of eq. 21 as a multiple of the dense covering radius.
    pub cluster_factor: f64,
    /// Clusters kept per representative whatever δ says (the most similar ones).
    pub min_clusters: usize,
    /// Most clusters kept per representative (the most similar ones).
    pub max_clusters: usize,
    /// Chains longer than this many dense covering radii are split into parts, each its own
    /// candidate (see [`candidates`]).
    pub split_factor: f64,
}

impl Default for MatcherParams {
    fn default() -> Self {
        Self {
            bins: 32,
            radius: 0.5,
            delta_factor: 3.0,
            delta_quantile: 0.5,
            cluster_factor: 2.5,
            min_clusters: 4,
            max_clusters: 12,
            split_factor: 3.0,
        }
    }
}

/// Cumulative area-weighted distance histograms of every dense sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Histograms {
    /// Bins per histogram.
    pub bins: usize,
    /// Ball radius ρ (in the metric's units).
    pub radius: f64,
    /// Row-major cumulative sums, one row of `bins` per dense sample.
    pub cumulative: Vec<f64>,
}

impl Histograms {
    /// Earth mover's distance between the histograms of dense samples `a` and `b`: the L1
    /// distance between their cumulative sums times the bin width.
    pub fn emd(&self, a: usize, b: usize) -> f64 {
        let (x, y) = (self.row(a), self.row(b));
        let width = self.radius / self.bins as f64;
        x.iter().zip(y).map(|(p, q)| (p - q).abs()).sum::<f64>() * width
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.cumulative[i * self.bins..(i + 1) * self.bins]
    }
}

/// Area-weighted histograms of distances within ρ of each dense sample (sec. 5.2).
pub fn histograms(
    distances: &DistanceMatrix,
    cell_area: &[f64],
    bins: usize,
    radius: f64,
) -> Histograms {
    let n = distances.len();
    let mut cumulative = vec![0.0; n * bins];
    for i in 0..n {
        let h = &mut cumulative[i * bins..(i + 1) * bins];
        for (j, &d) in distances.row(i).iter().enumerate() {
            if d <= radius {
                let bin = ((d / radius * bins as f64) as usize).min(bins - 1);
                h[bin] += cell_area[j];
            }
        }
        for b in 1..bins {
            h[b] += h[b - 1];
        }
    }
    Histograms {
        bins,
        radius,
        cumulative,
    }
}

/// One candidate image of a representative: an ε-separated cluster of H_δ (eq. 21).
#[derive(Debug, Clone, PartialEq)]
pub struct Cluster {
    /// The member with the most similar histogram (index into the dense set).
    pub image: u32,
    /// Its histogram distance to the representative.
    pub descriptor_distance: f64,
    /// Every member (indices into the dense set), most similar first.
    pub members: Vec<u32>,
}

/// Candidate images of every representative.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidates {
    /// Per representative (in the sampling's order), its clusters, most similar first.
    pub clusters: Vec<Vec<Cluster>>,
    /// δ of eq. 20 as calibrated.
    pub delta: f64,
    /// ε of eq. 21.
    pub epsilon: f64,
    /// ρ of the histograms.
    pub radius: f64,
}

impl Candidates {
    /// Whether dense sample `partner` is a member of one of representative `r`'s clusters.
    pub fn contains(&self, r: usize, partner: u32) -> bool {
        self.clusters[r]
            .iter()
            .any(|c| c.members.contains(&partner))
    }
}

/// Candidate recall against a ground truth: the fraction of representatives (with a known
/// partner) whose true partner's dense sample lies in one of their clusters.
pub fn recall(candidates: &Candidates, partner: &[Option<u32>]) -> f64 {
    let known: Vec<(usize, u32)> = partner
        .iter()
        .enumerate()
        .filter_map(|(r, p)| p.map(|p| (r, p)))
        .collect();
    if known.is_empty() {
        return f64::NAN;
    }
    let hits = known
        .iter()
        .filter(|&&(r, p)| candidates.contains(r, p))
        .count();
    hits as f64 / known.len() as f64
}

/// Candidate sets H_δ (eq. 20) of the representatives, split into ε-separated clusters
/// (eq. 21).
pub fn candidates(
    distances: &DistanceMatrix,
    sampling: &Sampling,
    params: &MatcherParams,
) -> Candidates {
    let n = distances.len();
    let radius = params.radius * distances.max();
    let h = histograms(distances, &sampling.cell_area, params.bins.max(1), radius);
    // δ from neighbouring samples.
    let mut neighbour_emd: Vec<f64> = (0..n)
        .filter_map(|i| {
            let row = distances.row(i);
            let nearest = (0..n)
                .filter(|&j| j != i)
                .min_by(|&a, &b| row[a].total_cmp(&row[b]))?;
            Some(h.emd(i, nearest))
        })
        .collect();
    neighbour_emd.sort_by(f64::total_cmp);
    let quantile = neighbour_emd
        .get(
            ((neighbour_emd.len() as f64 - 1.0) * params.delta_quantile.clamp(0.0, 1.0)).round()
                as usize,
        )
        .copied()
        .unwrap_or(0.0);
    let delta = params.delta_factor * quantile;
    let epsilon = params.cluster_factor * sampling.dense_radius;
    let clusters = (0..sampling.sparse)
        .map(|r| clusters_of(distances, &h, r, delta, epsilon, params))
        .collect();
    Candidates {
        clusters,
        delta,
        epsilon,
        radius,
    }
}

/// Clusters of one representative: samples by increasing EMD, joined into chains of at
/// most ε (union-find), until every sample within δ is in and at least `min_clusters`
/// clusters exist.
fn clusters_of(
    distances: &DistanceMatrix,
    h: &Histograms,
    r: usize,
    delta: f64,
    epsilon: f64,
    params: &MatcherParams,
) -> Vec<Cluster> {
    let n = distances.len();
    let mut order: Vec<(f64, u32)> = (0..n).map(|y| (h.emd(r, y), y as u32)).collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut parent: Vec<usize> = (0..n).collect();
    let mut added: Vec<usize> = Vec::new();
    let mut roots = 0usize;
    for &(e, y) in &order {
        if e > delta && roots >= params.min_clusters {
            break;
        }
        let y = y as usize;
        roots += 1;
        for &z in &added {
            if distances.get(y, z) <= epsilon {
                let (a, b) = (find(&mut parent, y), find(&mut parent, z));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                    roots -= 1;
                }
            }
        }
        added.push(y);
    }
    // Group members by root, in order of first (most similar) member.
    let mut by_root: Vec<(usize, Cluster)> = Vec::new();
    for (rank, &y) in added.iter().enumerate() {
        let root = find(&mut parent, y);
        match by_root.iter_mut().find(|(root_of, _)| *root_of == root) {
            Some((_, c)) => c.members.push(y as u32),
            None => by_root.push((
                root,
                Cluster {
                    image: y as u32,
                    descriptor_distance: order[rank].0,
                    members: vec![y as u32],
                },
            )),
        }
    }
    // A chain may run long (through the torso, or from a point near the symmetry plane to its
    // mirror image); one image per chain would hide every other place it reaches. Each chain
    // is split around greedy centres at least `split` apart, most similar first, and every
    // part is a candidate.
    let split = params.split_factor * epsilon / params.cluster_factor.max(f64::MIN_POSITIVE);
    let mut parts: Vec<Cluster> = Vec::new();
    let emd_of: std::collections::HashMap<u32, f64> = order.iter().map(|&(e, y)| (y, e)).collect();
    for (_, chain) in by_root {
        let mut centres: Vec<Cluster> = Vec::new();
        for &y in &chain.members {
            let nearest = centres
                .iter_mut()
                .map(|c| (distances.get(c.image as usize, y as usize), c))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            match nearest {
                Some((d, c)) if d <= split => c.members.push(y),
                _ => centres.push(Cluster {
                    image: y,
                    descriptor_distance: emd_of[&y],
                    members: vec![y],
                }),
            }
        }
        parts.extend(centres);
    }
    parts.sort_by(|a, b| {
        a.descriptor_distance
            .total_cmp(&b.descriptor_distance)
            .then(a.image.cmp(&b.image))
    });
    parts.truncate(params.max_clusters);
    parts
}

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a line at 0, 1, 2, …: a path metric.
    fn line(n: usize) -> DistanceMatrix {
        DistanceMatrix::from_values(
            n,
            (0..n * n)
                .map(|k| ((k / n) as f64 - (k % n) as f64).abs())
                .collect(),
        )
    }

    #[test]
    fn emd_of_shifted_unit_masses_is_the_shift() {
        let h = Histograms {
            bins: 4,
            radius: 4.0,
            cumulative: vec![1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0],
        };
        assert!((h.emd(0, 1) - 2.0).abs() < 1e-12);
        assert_eq!(h.emd(0, 0), 0.0);
    }

    #[test]
    fn mirror_points_of_a_symmetric_line_are_candidates() {
        // 21 points on a segment, reflected by i -> 20 - i; representative 0 is the endpoint.
        let n = 21;
        let d = line(n);
        let mut points: Vec<u32> = vec![0, 20, 10];
        points.extend((1..n as u32).filter(|p| ![20, 10].contains(p)));
        // Reorder the matrix into sampling order.
        let values = (0..n * n)
            .map(|k| d.get(points[k / n] as usize, points[k % n] as usize))
            .collect();
        let d = DistanceMatrix::from_values(n, values);
        let sampling = Sampling {
            points: points.clone(),
            sparse: 3,
            dense_radius: 1.0,
            sparse_radius: 5.0,
            nearest: (0..n as u32).collect(),
            distance_to_nearest: vec![0.0; n],
            cell_area: vec![1.0 / n as f64; n],
        };
        let params = MatcherParams {
            radius: 0.3,
            min_clusters: 1,
            cluster_factor: 1.0,
            ..Default::default()
        };
        let c = candidates(&d, &sampling, &params);
        // The endpoint's clusters: itself and the other endpoint (sample index 1).
        assert!(c.contains(0, 0) && c.contains(0, 1), "{:?}", c.clusters[0]);
        assert!(
            !c.contains(0, 2),
            "the midpoint does not look like an endpoint"
        );
        assert_eq!(recall(&c, &[Some(1), Some(0), Some(2)]), 1.0);
    }
}
