//! Branch-and-bound stage of diffsym (paper sec. 3 and 5.2): from the representatives'
//! candidate images to the ranked list of approximate symmetries.
//!
//! # Layout
//!
//! * [`coarse`]: the whole chain (distance cache → sampler → matcher → search) in one call.
//! * [`search`]: depth-first branch-and-bound over injective assignments of the
//!   representatives to their candidates, pruned by the partial distortion (a lower bound of
//!   the full one), enumerating every assignment whose distortion is at most ε; ε is relative
//!   to the representatives' diameter and widened (doubled, a few times) when nothing but
//!   the identity fits. Node and time budgets stop it with a warning, never a hang.
//! * The found maps are reduced to the local minima of eq. 11 under the map distance of
//!   eq. 9, refined (each representative's image moved to the nearby dense sample that lowers
//!   the distortion most) and ranked: the identity first, then by distortion.
//! * Each kept symmetry is extended to the dense set (the coarse dense map GMDS starts
//!   from): a dense sample goes to the sample whose distances to the matched images best
//!   repeat its own distances to the representatives.
//! * Its kind comes from the map itself: the dense samples' Voronoi cells meet in oriented
//!   triangles of the mesh; a map that sends most of these small triangles to reversed ones
//!   (relative to the surface normal there) reverses orientation: a reflection.
//!
//! Distortion: eq. 6 (L∞) is the definition and is always reported, but one representative
//! near a glued contact spoils it (DESIGN.md §3), so ranking and pruning use the robust form
//! of [`Distortion`], chosen by measurement (README, "Choosing the robust distortion").

#![warn(missing_docs)]

pub mod coarse;

use diffsym_laplacian::vec3::{cross, dot, sub};
use std::time::{Duration, Instant};

use diffsym_distance::DistanceMatrix;
use diffsym_matcher::Candidates;
use diffsym_sampler::Sampling;

/// The distortion a search ranks by (eq. 6 and robust relatives), over the pairs of
/// representatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// max |d(x,x') − d(f(x),f(x'))| (eq. 6).
    Max,
    /// √(mean of the squared pair distortions): an L2 form, as the paper's GMDS uses.
    Rms,
}

/// Parameters of the search; `Default` is the project's measured choice.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchParams {
    /// Distortion to rank and prune by.
    pub distortion: Distortion,
    /// ε: assignments with distortion at most ε × the representatives' diameter are kept.
    pub epsilon: f64,
    /// Times ε is doubled when no assignment but the identity fits.
    pub epsilon_doublings: usize,
    /// Radius of the neighbourhood of eq. 10-11, as a multiple of the sparse covering
    /// radius: a map is kept if no map within it has a lower distortion.
    pub local_radius: f64,
    /// Refinement: a representative's image may move to dense samples within this many dense
    /// covering radii of its candidate.
    pub refine_radius: f64,
    /// Most symmetries returned (the identity included).
    pub max_symmetries: usize,
    /// Local minima (the best by representative distortion) ranked by their extension.
    pub max_ranked: usize,
    /// Dense samples (the first ones, representatives included) a map is extended to for
    /// ranking, its distortion there being the ranking distortion; at most the number of
    /// representatives ranks by the representatives alone (the default: measured, ranking by
    /// a 150-point extension found the reflection first on 3 of 7 test meshes against 4 of 7).
    pub rank_points: usize,
    /// Most assignments kept from the enumeration (lowest distortion first).
    pub max_assignments: usize,
    /// Most search nodes visited.
    pub node_budget: u64,
    /// Most time spent enumerating.
    pub time_budget: Duration,
}

impl Default for SearchParams {
    fn default() -> Self {
        Self {
            distortion: Distortion::Rms,
            epsilon: 0.1,
            epsilon_doublings: 3,
            local_radius: 1.0,
            refine_radius: 3.0,
            max_symmetries: 8,
            max_ranked: 64,
            rank_points: 0,
            max_assignments: 4000,
            node_budget: 20_000_000,
            time_budget: Duration::from_secs(2),
        }
    }
}

/// What a symmetry does to orientation, decided from the map itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SymmetryKind {
    /// Every representative stays (within the neighbourhood of eq. 10).
    Identity,
    /// Orientation-reversing: most small oriented triangles of the dense set map to reversed
    /// ones.
    Reflection,
    /// Anything else (orientation-preserving non-identity, or mixed).
    Other,
}

impl SymmetryKind {
    /// The name used in `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            SymmetryKind::Identity => "identity",
            SymmetryKind::Reflection => "reflection",
            SymmetryKind::Other => "other",
        }
    }
}

/// One approximate symmetry (a local minimum of eq. 11).
#[derive(Debug, Clone, PartialEq)]
pub struct Symmetry {
    /// Rank, 0 for the identity.
    pub id: usize,
    /// Identity, reflection or other.
    pub kind: SymmetryKind,
    /// The ranking distortion ([`SearchParams::distortion`]) over the representatives (or over
    /// the extension to [`SearchParams::rank_points`] dense samples when set), relative to the
    /// representatives' diameter.
    pub distortion: f64,
    /// L∞ distortion (eq. 6) over the representatives, relative to their diameter.
    pub max_distortion: f64,
    /// Per representative, the index (into the dense set) of its image.
    pub images: Vec<u32>,
    /// Coarse sparse correspondence as cleaned-mesh vertices: (representative, image).
    pub pairs: Vec<(u32, u32)>,
    /// Coarse dense map: per dense sample, the index of its image sample.
    pub dense_map: Vec<u32>,
    /// Fraction of the dense set's oriented triangles the dense map reverses.
    pub reversed_fraction: f64,
}

/// Why the enumeration stopped early, if it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BudgetHit {
    /// The node budget ran out.
    Nodes,
    /// The time budget ran out.
    Time,
}

/// Counters of one search.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SearchStats {
    /// Search nodes (partial assignments) visited.
    pub nodes_visited: u64,
    /// Nodes cut by the lower bound.
    pub nodes_pruned: u64,
    /// Complete assignments within ε.
    pub assignments: usize,
    /// ε finally used, relative to the representatives' diameter.
    pub epsilon: f64,
    /// Local minima before the cap on the number of symmetries.
    pub local_minima: usize,
    /// Set when a budget stopped the enumeration.
    pub budget_hit: Option<BudgetHit>,
    /// Seconds of the whole search (enumeration, refinement, extension).
    pub seconds: f64,
}

/// The ranked symmetries of one mesh and how the search went.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchResult {
    /// Identity first, then by increasing distortion.
    pub symmetries: Vec<Symmetry>,
    /// Counters.
    pub stats: SearchStats,
}

/// The mesh geometry the orientation test reads: cleaned positions and triangles.
#[derive(Debug, Clone, Copy)]
pub struct Surface<'a> {
    /// Vertex positions (any units).
    pub positions: &'a [[f64; 3]],
    /// Consistently oriented triangles.
    pub triangles: &'a [[u32; 3]],
}

/// Finds the approximate symmetries of one mesh from its dense distances, sampling and the
/// representatives' candidates.
pub fn search(
    distances: &DistanceMatrix,
    sampling: &Sampling,
    candidates: &Candidates,
    surface: Surface<'_>,
    params: &SearchParams,
) -> SearchResult {
    let start = Instant::now();
    let k = sampling.sparse;
    let diameter = (0..k)
        .flat_map(|i| (0..k).map(move |j| (i, j)))
        .map(|(i, j)| distances.get(i, j))
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    // Candidate images per representative; the identity is always possible.
    let options: Vec<Vec<u32>> = (0..k)
        .map(|r| {
            // Parts of the representative's own chain inside the eq. 10 ball around it are the
            // identity's basin: leaving them out keeps near-identity variants from filling the
            // enumeration (measured: on most kids they did, and only the identity remained).
            let mut o: Vec<u32> = candidates.clusters[r]
                .iter()
                .map(|c| c.image)
                .filter(|&i| {
                    i == r as u32
                        || distances.get(r, i as usize)
                            > params.local_radius * sampling.sparse_radius
                })
                .collect();
            if !o.contains(&(r as u32)) {
                o.insert(0, r as u32);
            }
            o
        })
        .collect();
    let mut stats = SearchStats::default();
    let mut epsilon = params.epsilon;
    let mut found;
    let mut doublings = 0;
    loop {
        found = enumerate(
            distances,
            &options,
            params,
            epsilon * diameter,
            &mut stats,
            start,
        );
        let non_identity = found
            .iter()
            .any(|a| a.images.iter().enumerate().any(|(r, &i)| i != r as u32));
        if non_identity || doublings >= params.epsilon_doublings || stats.budget_hit.is_some() {
            break;
        }
        doublings += 1;
        epsilon *= 2.0;
    }
    stats.epsilon = epsilon;
    stats.assignments = found.len();
    // Keep the local minima of eq. 11 under eq. 9, then refine those.
    found.sort_by(|a, b| {
        a.cost
            .total_cmp(&b.cost)
            .then_with(|| a.images.cmp(&b.images))
    });
    found.dedup_by(|a, b| a.images == b.images);
    // eq. 11: g is kept when no map within the eq. 10 ball has a lower distortion.
    let local_radius = params.local_radius * sampling.sparse_radius;
    let minima: Vec<Assignment> = (0..found.len())
        .filter(|&g| {
            !found[..g].iter().any(|f| {
                f.cost < found[g].cost
                    && map_distance(distances, &f.images, &found[g].images) <= local_radius
            })
        })
        .map(|g| found[g].clone())
        .collect();
    let mut minima = minima;
    stats.local_minima = minima.len();
    let refine_radius = params.refine_radius * sampling.dense_radius;
    minima.truncate(params.max_ranked.max(params.max_symmetries));
    for a in &mut minima {
        refine(distances, a, refine_radius, params.distortion);
    }
    minima.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    // The identity first (it has distortion 0 and is always a local minimum).
    let identity: Vec<u32> = (0..k as u32).collect();
    minima.retain(|m| map_distance(distances, &m.images, &identity) > local_radius);
    // Rank by the distortion of each map extended to the first `rank_points` dense samples:
    // a partial swap (one pair of limbs) distorts the representatives hardly more than the
    // full reflection does, but cannot be extended over the body without tearing.
    if params.rank_points > k {
        minima.truncate(params.max_ranked.max(1));
        let m = params.rank_points.min(distances.len());
        for a in &mut minima {
            let extended = extend_prefix(distances, &a.images, m);
            a.cost = distortion_of(distances, &extended, params.distortion);
        }
        minima.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    }
    minima.insert(
        0,
        Assignment {
            images: identity.clone(),
            cost: 0.0,
        },
    );
    minima.truncate(params.max_symmetries.max(1));
    let triangles = oriented_cell_triangles(sampling, surface.triangles);
    let normals = vertex_normals(surface);
    let symmetries = minima
        .into_iter()
        .enumerate()
        .map(|(id, a)| {
            let dense_map = if id == 0 {
                (0..distances.len() as u32).collect()
            } else {
                extend(distances, &a.images)
            };
            let reversed_fraction =
                reversed_fraction(&triangles, &dense_map, sampling, surface, &normals);
            let kind = if id == 0 {
                SymmetryKind::Identity
            } else if reversed_fraction > 0.5 {
                SymmetryKind::Reflection
            } else {
                SymmetryKind::Other
            };
            let points = &sampling.points;
            Symmetry {
                id,
                kind,
                distortion: a.cost / diameter,
                max_distortion: distortion_of(distances, &a.images, Distortion::Max) / diameter,
                pairs: a
                    .images
                    .iter()
                    .enumerate()
                    .map(|(r, &i)| (points[r], points[i as usize]))
                    .collect(),
                images: a.images,
                dense_map,
                reversed_fraction,
            }
        })
        .collect::<Vec<Symmetry>>();
    stats.seconds = start.elapsed().as_secs_f64();
    if let Some(hit) = stats.budget_hit {
        tracing::warn!(
            ?hit,
            nodes = stats.nodes_visited,
            "symmetry search stopped by its budget"
        );
    }
    tracing::debug!(
        nodes_visited = stats.nodes_visited,
        nodes_pruned = stats.nodes_pruned,
        assignments = stats.assignments,
        local_minima = stats.local_minima,
        epsilon = stats.epsilon,
        seconds = stats.seconds,
        "symmetry search"
    );
    SearchResult { symmetries, stats }
}

/// A complete assignment and its ranking cost (absolute units).
#[derive(Debug, Clone)]
struct Assignment {
    images: Vec<u32>,
    cost: f64,
}

/// Depth-first branch-and-bound; returns at most `max_assignments` assignments with cost ≤
/// `bound`, cheapest kept.
fn enumerate(
    distances: &DistanceMatrix,
    options: &[Vec<u32>],
    params: &SearchParams,
    bound: f64,
    stats: &mut SearchStats,
    start: Instant,
) -> Vec<Assignment> {
    let k = options.len();
    // Fewest options first: the tree narrows early.
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by_key(|&r| (options[r].len(), r));
    let pairs = (k * (k - 1) / 2).max(1) as f64;
    let mut state = Enumeration {
        distances,
        options,
        order: &order,
        params,
        bound,
        pairs,
        images: vec![u32::MAX; k],
        found: Vec::new(),
        stats,
        start,
    };
    state.descend(0, 0.0, 0.0);
    let mut found = std::mem::take(&mut state.found);
    found.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    found.truncate(params.max_assignments);
    found
}

struct Enumeration<'a> {
    distances: &'a DistanceMatrix,
    options: &'a [Vec<u32>],
    order: &'a [usize],
    params: &'a SearchParams,
    bound: f64,
    pairs: f64,
    images: Vec<u32>,
    found: Vec<Assignment>,
    stats: &'a mut SearchStats,
    start: Instant,
}

impl Enumeration<'_> {
    /// Assigns `order[depth]`, given the partial squared sum and max so far.
    fn descend(&mut self, depth: usize, squares: f64, max: f64) {
        if self.stats.budget_hit.is_some() {
            return;
        }
        self.stats.nodes_visited += 1;
        if self.stats.nodes_visited >= self.params.node_budget {
            self.stats.budget_hit = Some(BudgetHit::Nodes);
            return;
        }
        if self.stats.nodes_visited.is_multiple_of(4096)
            && self.start.elapsed() > self.params.time_budget
        {
            self.stats.budget_hit = Some(BudgetHit::Time);
            return;
        }
        if depth == self.order.len() {
            let cost = match self.params.distortion {
                Distortion::Max => max,
                Distortion::Rms => (squares / self.pairs).sqrt(),
            };
            self.found.push(Assignment {
                images: self.images.clone(),
                cost,
            });
            // Keep memory bounded: drop the worst half when far over the cap.
            if self.found.len() >= 4 * self.params.max_assignments.max(1) {
                self.found.sort_by(|a, b| a.cost.total_cmp(&b.cost));
                self.found.truncate(self.params.max_assignments.max(1));
                self.bound = self
                    .bound
                    .min(self.found.last().map_or(self.bound, |a| a.cost));
            }
            return;
        }
        let r = self.order[depth];
        for o in 0..self.options[r].len() {
            let image = self.options[r][o];
            if self.order[..depth].iter().any(|&q| self.images[q] == image) {
                continue;
            }
            let (mut s, mut m) = (squares, max);
            for &q in &self.order[..depth] {
                let e = (self.distances.get(r, q)
                    - self.distances.get(image as usize, self.images[q] as usize))
                .abs();
                s += e * e;
                m = m.max(e);
            }
            let lower = match self.params.distortion {
                Distortion::Max => m,
                Distortion::Rms => (s / self.pairs).sqrt(),
            };
            if lower > self.bound {
                self.stats.nodes_pruned += 1;
                continue;
            }
            self.images[r] = image;
            self.descend(depth + 1, s, m);
            self.images[r] = u32::MAX;
        }
    }
}

/// The distortion of a complete assignment in absolute units.
fn distortion_of(distances: &DistanceMatrix, images: &[u32], kind: Distortion) -> f64 {
    let k = images.len();
    let (mut squares, mut max) = (0.0, 0.0f64);
    for i in 0..k {
        for j in i + 1..k {
            let e =
                (distances.get(i, j) - distances.get(images[i] as usize, images[j] as usize)).abs();
            squares += e * e;
            max = max.max(e);
        }
    }
    match kind {
        Distortion::Max => max,
        Distortion::Rms => (squares / (k * (k - 1) / 2).max(1) as f64).sqrt(),
    }
}

/// Coordinate descent: each representative's image moves to the dense sample within
/// `radius` of it that lowers the distortion most; two sweeps.
fn refine(distances: &DistanceMatrix, a: &mut Assignment, radius: f64, kind: Distortion) {
    let k = a.images.len();
    let n = distances.len();
    for _ in 0..2 {
        for r in 0..k {
            let current = a.images[r] as usize;
            let local = |image: usize, images: &[u32]| -> f64 {
                (0..k)
                    .filter(|&q| q != r)
                    .map(|q| {
                        let e = distances.get(r, q) - distances.get(image, images[q] as usize);
                        e * e
                    })
                    .sum()
            };
            let mut best = (local(current, &a.images), current);
            for y in 0..n {
                if y == current
                    || distances.get(current, y) > radius
                    || a.images.contains(&(y as u32))
                {
                    continue;
                }
                let c = local(y, &a.images);
                if c < best.0 {
                    best = (c, y);
                }
            }
            a.images[r] = best.1 as u32;
        }
    }
    a.cost = distortion_of(distances, &a.images, kind);
}

/// eq. 9 on the representatives: max_i d(f(x_i), g(x_i)).
fn map_distance(distances: &DistanceMatrix, f: &[u32], g: &[u32]) -> f64 {
    f.iter()
        .zip(g)
        .map(|(&a, &b)| distances.get(a as usize, b as usize))
        .fold(0.0, f64::max)
}

/// The images of the first `m` dense samples: the representatives keep theirs, the others
/// are placed by [`extend`]'s signature rule.
fn extend_prefix(distances: &DistanceMatrix, images: &[u32], m: usize) -> Vec<u32> {
    let n = distances.len();
    let k = images.len();
    let mut out: Vec<u32> = images.to_vec();
    for p in k..m {
        let mut best = (f64::INFINITY, 0u32);
        for q in 0..n {
            let c: f64 = (0..k)
                .map(|i| {
                    let e = distances.get(p, i) - distances.get(q, images[i] as usize);
                    e * e
                })
                .sum();
            if c < best.0 {
                best = (c, q as u32);
            }
        }
        out.push(best.1);
    }
    out
}

/// The coarse dense map: each dense sample p goes to the sample q minimising
/// Σ_i (d(p, x_i) − d(q, f(x_i)))², its distance signature to the representatives.
fn extend(distances: &DistanceMatrix, images: &[u32]) -> Vec<u32> {
    let n = distances.len();
    let k = images.len();
    // Columns of the signatures, contiguous per sample.
    let source: Vec<f64> = (0..n)
        .flat_map(|p| (0..k).map(move |i| (p, i)))
        .map(|(p, i)| distances.get(p, i))
        .collect();
    let target: Vec<f64> = (0..n)
        .flat_map(|q| images.iter().map(move |&f| (q, f)))
        .map(|(q, f)| distances.get(q, f as usize))
        .collect();
    (0..n)
        .map(|p| {
            let sp = &source[p * k..(p + 1) * k];
            let mut best = (f64::INFINITY, 0u32);
            for q in 0..n {
                let tq = &target[q * k..(q + 1) * k];
                let c: f64 = sp.iter().zip(tq).map(|(a, b)| (a - b) * (a - b)).sum();
                if c < best.0 {
                    best = (c, q as u32);
                }
            }
            best.1
        })
        .collect()
}

/// Oriented triangles of dense samples: mesh triangles whose corners lie in three different
/// Voronoi cells, as (cell, cell, cell) in the mesh's orientation, each once.
fn oriented_cell_triangles(sampling: &Sampling, triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    for t in triangles {
        let c = t.map(|v| sampling.nearest[v as usize]);
        if c[0] == c[1] || c[1] == c[2] || c[0] == c[2] {
            continue;
        }
        let mut key = c;
        key.sort_unstable();
        if seen.insert(key) {
            out.push(c);
        }
    }
    out
}

/// Area-weighted vertex normals of the mesh (unnormalised).
fn vertex_normals(surface: Surface<'_>) -> Vec<[f64; 3]> {
    let mut normals = vec![[0.0; 3]; surface.positions.len()];
    for t in surface.triangles {
        let p = t.map(|v| surface.positions[v as usize]);
        let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        for &v in t {
            for c in 0..3 {
                normals[v as usize][c] += n[c];
            }
        }
    }
    normals
}

/// Fraction of the oriented sample triangles whose images (three distinct samples) turn the
/// other way about the surface normal at the image.
fn reversed_fraction(
    triangles: &[[u32; 3]],
    dense_map: &[u32],
    sampling: &Sampling,
    surface: Surface<'_>,
    normals: &[[f64; 3]],
) -> f64 {
    let sign = |cells: [u32; 3]| -> f64 {
        let v = cells.map(|c| sampling.points[c as usize] as usize);
        let p = v.map(|i| surface.positions[i]);
        let n = [0, 1, 2].map(|c| normals[v[0]][c] + normals[v[1]][c] + normals[v[2]][c]);
        dot(n, cross(sub(p[1], p[0]), sub(p[2], p[0])))
    };
    let (mut reversed, mut counted) = (0usize, 0usize);
    for &t in triangles {
        let image = t.map(|c| dense_map[c as usize]);
        if image[0] == image[1] || image[1] == image[2] || image[0] == image[2] {
            continue;
        }
        let (before, after) = (sign(t), sign(image));
        if before == 0.0 || after == 0.0 {
            continue;
        }
        counted += 1;
        if before * after < 0.0 {
            reversed += 1;
        }
    }
    if counted == 0 {
        0.0
    } else {
        reversed as f64 / counted as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coarse::{CoarseParams, coarse_symmetries};
    use diffsym_sampler::SamplingParams;
    use faer::Par;

    /// The demo figure: positions, triangles, exact mirror map, operators, eigenbasis.
    type Demo = (
        Vec<[f64; 3]>,
        Vec<[u32; 3]>,
        Vec<u32>,
        diffsym_laplacian::Operators,
        diffsym_eigensolver::Eigenbasis,
    );

    fn demo() -> Demo {
        let ((positions, triangles), mirror) = diffsym_loader::procedural::demo_figure(4);
        let operators = diffsym_laplacian::assemble(&positions, &triangles).unwrap();
        let basis = diffsym_eigensolver::solve(
            &operators,
            &diffsym_eigensolver::EigenParams {
                count: 60,
                ..Default::default()
            },
            Par::Seq,
        )
        .unwrap();
        (positions, triangles, mirror, operators, basis)
    }

    #[test]
    fn the_demo_figures_mirror_is_the_best_symmetry_and_a_reflection() {
        let (positions, triangles, mirror, operators, basis) = demo();
        let params = CoarseParams {
            sampling: SamplingParams {
                dense: 400,
                ..Default::default()
            },
            ..Default::default()
        };
        let coarse = coarse_symmetries(
            &positions,
            &triangles,
            &operators,
            &basis,
            &params,
            Par::Seq,
        )
        .unwrap();
        let symmetries = &coarse.result.symmetries;
        assert_eq!(symmetries[0].kind, SymmetryKind::Identity);
        assert_eq!(symmetries[0].distortion, 0.0);
        let best = &symmetries[1];
        assert_eq!(best.kind, SymmetryKind::Reflection, "{best:?}");
        // The representatives land near their mirror images: most within one dense covering
        // radius, all within three (measured: 7 of 10 exactly, the worst at 2.0 radii).
        let embedding = coarse.cache.embedding().unwrap();
        let radius = coarse.sampling.dense_radius;
        let errors: Vec<f64> = best
            .pairs
            .iter()
            .map(|&(vertex, image)| embedding.distance(image, mirror[vertex as usize]))
            .collect();
        assert!(
            errors.iter().all(|&e| e <= 3.0 * radius),
            "{errors:?} (radius {radius})"
        );
        assert!(
            errors.iter().filter(|&&e| e <= radius).count() >= 6,
            "{errors:?} (radius {radius})"
        );
        // Well below the next map, a partial swap.
        assert!(
            best.distortion * 3.0 < symmetries[2].distortion,
            "{symmetries:?}"
        );
        assert!(best.reversed_fraction > 0.8, "{}", best.reversed_fraction);
        assert!(coarse.result.stats.nodes_visited > 0);
    }

    #[test]
    fn a_node_budget_stops_the_search_with_a_warning_not_a_hang() {
        let (positions, triangles, _, operators, basis) = demo();
        let params = CoarseParams {
            sampling: SamplingParams {
                dense: 200,
                ..Default::default()
            },
            search: SearchParams {
                node_budget: 5,
                ..Default::default()
            },
            ..Default::default()
        };
        let coarse = coarse_symmetries(
            &positions,
            &triangles,
            &operators,
            &basis,
            &params,
            Par::Seq,
        )
        .unwrap();
        assert_eq!(coarse.result.stats.budget_hit, Some(BudgetHit::Nodes));
        assert!(coarse.result.stats.nodes_visited <= 5);
        assert_eq!(coarse.result.symmetries[0].kind, SymmetryKind::Identity);
    }

    #[test]
    fn distortion_forms_agree_on_an_isometry_and_differ_on_one_bad_pair() {
        // Four points on a line and their reversal: an exact isometry.
        let d = DistanceMatrix::from_values(
            4,
            (0..16)
                .map(|k| ((k / 4) as f64 - (k % 4) as f64).abs())
                .collect(),
        );
        let reversal = [3, 2, 1, 0];
        assert_eq!(distortion_of(&d, &reversal, Distortion::Max), 0.0);
        assert_eq!(distortion_of(&d, &reversal, Distortion::Rms), 0.0);
        // Swapping only the two middle points distorts two pairs by 1 and one pair not at all.
        let swap = [0, 2, 1, 3];
        assert_eq!(distortion_of(&d, &swap, Distortion::Max), 1.0);
        let rms = distortion_of(&d, &swap, Distortion::Rms);
        assert!((rms - (4.0f64 / 6.0).sqrt()).abs() < 1e-12, "{rms}");
        assert_eq!(map_distance(&d, &reversal, &[0, 1, 2, 3]), 3.0);
    }
}
