//! Branch-and-bound stage of diffsym (paper sec. 3 and 5.2): from the representatives'
//! candidate images to the ranked list of approximate symmetries.
//!
//! # Layout
//!
//! * [`coarse`]: the whole chain (distance cache → sampler → matcher → search) in one call.
//! * [`space`]: the symmetry space (sec. 3.3): many admissible maps at a larger ε, their
//!   distortions and the matrix of their eq. 9 distances, for the picture of fig. 5-6.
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
pub mod space;
pub mod spectral;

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
    /// Local minima (the best by representative distortion) extended to the dense set,
    /// refined there and ranked by their dense distortion.
    pub max_ranked: usize,
    /// At most this fraction of the representatives may stay within the eq. 10 ball of
    /// themselves in an enumerated map: maps closer to the identity are its basin, not new
    /// symmetries (measured: without the limit, near-identity variants filled the enumeration
    /// and hid the reflection on david1, michael1 and most kids).
    pub max_stationary: f64,
    /// The dense refinement (local stress over neighbouring dense samples).
    pub dense: DenseRefinement,
    /// Most assignments kept from the enumeration (lowest distortion first).
    pub max_assignments: usize,
    /// Representatives an assignment may leave unassigned: the trimmed form of the
    /// distortion. An unassigned representative adds no term to the partial distortion (the
    /// bound stays a lower bound) nor to the assignment's cost, which is over the assigned
    /// pairs only; at the leaf it takes the dense sample, among the first
    /// [`DenseRefinement::rank_samples`], that best repeats its distances to the others'
    /// images, and as an outlier it steers neither the refinement nor the dense extension.
    /// Under glue the true reflection's own distortion exceeds ε on some kids (measured:
    /// kids 04, 12, 13 at 0.12-0.18 of the diameter; kid04 0.007 with its two worst
    /// representatives left out). Off by default: 1 ranks the reflection first on one more
    /// of the 27 shared meshes but sends two more dense maps above 0.05 (README).
    pub max_free: usize,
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
            max_ranked: 16,
            max_stationary: 0.6,
            dense: DenseRefinement::default(),
            max_assignments: 4000,
            max_free: 0,
            node_budget: 20_000_000,
            time_budget: Duration::from_secs(2),
        }
    }
}

/// The dense refinement of each candidate map on the dense samples, and the dense distortion
/// it is ranked by. Radii are multiples of the dense covering radius.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseRefinement {
    /// Neighbours whose distances the local distortion compares: samples within this radius.
    pub near: f64,
    /// Neighbours a sample's stress sums over while it moves: samples within this radius, at
    /// most `wide_count` of them (the nearest).
    pub wide: f64,
    /// See `wide`.
    pub wide_count: usize,
    /// A sample's image moves to samples within this radius of its current image.
    pub step: f64,
    /// The first this many dense samples (spread over the shape: farthest-point order) also
    /// enter every sample's stress, so a region cannot drift away from the rest.
    pub anchors: usize,
    /// Weight of the anchors' stress against the neighbours' (per term, after scaling both
    /// to the same number of terms).
    pub anchor_weight: f64,
    /// Most Gauss-Seidel sweeps over the dense set.
    pub sweeps: usize,
    /// Maps are refined and ranked on the first this many dense samples (a coarser covering,
    /// radii scaled to it), then the kept ones are carried to the whole dense set.
    pub rank_samples: usize,
    /// Sweeps on the whole dense set after that (step and wide radii at its own scale, half
    /// the ranking's).
    pub final_sweeps: usize,
    /// Ranking cost = dense distortion × (1 + `fold_weight` × the fraction of the dense cells'
    /// triangles in the map's minority orientation): an isometry of a connected surface keeps
    /// or reverses orientation everywhere, so folds mark a map that is not one.
    pub fold_weight: f64,
    /// A refined map that keeps more than `identity_fraction` of the samples within
    /// `identity_radius` of themselves is the identity's, not a symmetry of its own.
    pub identity_fraction: f64,
    /// See `identity_fraction`.
    pub identity_radius: f64,
}

impl Default for DenseRefinement {
    fn default() -> Self {
        Self {
            near: 6.0,
            wide: 12.0,
            wide_count: 64,
            step: 6.0,
            identity_radius: 2.0,
            anchors: 40,
            anchor_weight: 0.1,
            sweeps: 5,
            rank_samples: 300,
            final_sweeps: 2,
            identity_fraction: 0.5,
            fold_weight: 3.0,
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
    /// The ranking distortion: the dense distortion, raised by the map's folds
    /// ([`DenseRefinement::fold_weight`]).
    pub distortion: f64,
    /// L∞ distortion (eq. 6) over the representatives, relative to their diameter.
    pub max_distortion: f64,
    /// Mean relative distortion of neighbouring dense samples under the refined dense map.
    pub dense_distortion: f64,
    /// Per representative, the index (into the dense set) of its image.
    pub images: Vec<u32>,
    /// Coarse sparse correspondence as cleaned-mesh vertices: (representative, image).
    pub pairs: Vec<(u32, u32)>,
    /// Coarse dense map: per dense sample, the index of its image sample.
    pub dense_map: Vec<u32>,
    /// Fraction of the dense set's oriented triangles the dense map reverses.
    pub reversed_fraction: f64,
}

impl Symmetry {
    /// A symmetry found outside the search, the dense-sample map `dense_map` (per dense
    /// sample, the index of its image sample), measured as [`search`] measures its own on
    /// the whole dense set (dense distortion with the fold factor, eq. 6's L∞ over the
    /// representatives, orientation) but not refined, so that the run can list it beside
    /// them. `id` is its place in that list.
    pub fn measured(
        id: usize,
        dense_map: Vec<u32>,
        distances: &DistanceMatrix,
        sampling: &Sampling,
        surface: Surface<'_>,
        params: &SearchParams,
    ) -> Symmetry {
        let k = sampling.sparse.min(dense_map.len());
        let diameter = representatives_diameter(distances, k);
        let (hoods, triangles) = whole_dense_set(distances, sampling, surface, &params.dense);
        let reversed = reversed_fraction(
            &triangles,
            &dense_map,
            &sampling.points,
            surface,
            &vertex_normals(surface),
        );
        let dense_distortion = local_distortion(distances, &hoods, &dense_map);
        let folded = reversed.min(1.0 - reversed);
        let images = dense_map[..k].to_vec();
        let points = &sampling.points;
        Symmetry {
            id,
            kind: if reversed > 0.5 {
                SymmetryKind::Reflection
            } else {
                SymmetryKind::Other
            },
            distortion: dense_distortion * (1.0 + params.dense.fold_weight * folded),
            max_distortion: distortion_of(distances, &images, Distortion::Max) / diameter,
            dense_distortion,
            pairs: images
                .iter()
                .enumerate()
                .map(|(i, &image)| (points[i], points[image as usize]))
                .collect(),
            images,
            dense_map,
            reversed_fraction: reversed,
        }
    }
}

/// The largest distance among the first `k` dense samples (the representatives): the
/// search's distortions are relative to it.
fn representatives_diameter(distances: &DistanceMatrix, k: usize) -> f64 {
    (0..k)
        .flat_map(|i| (0..k).map(move |j| (i, j)))
        .map(|(i, j)| distances.get(i, j))
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE)
}

/// The neighbourhoods and oriented cell triangles of the whole dense set, where the maps are
/// measured last: with the step and wide radii of `dense` halved (the maps are close there).
fn whole_dense_set(
    distances: &DistanceMatrix,
    sampling: &Sampling,
    surface: Surface<'_>,
    dense: &DenseRefinement,
) -> (Neighbourhoods, Vec<[u32; 3]>) {
    let fine = DenseRefinement {
        step: dense.step / 2.0,
        wide: dense.wide / 2.0,
        ..dense.clone()
    };
    (
        Neighbourhoods::new(distances, sampling.dense_radius, &fine),
        oriented_cell_triangles(&sampling.nearest, surface.triangles),
    )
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
/// representatives' candidates. `seeds` are further candidate maps from elsewhere (dense
/// sample to dense sample, e.g. [`spectral::sign_flip_maps`]): they are refined and ranked
/// with the enumerated ones.
pub fn search(
    distances: &DistanceMatrix,
    sampling: &Sampling,
    candidates: &Candidates,
    seeds: &[Vec<u32>],
    surface: Surface<'_>,
    params: &SearchParams,
) -> SearchResult {
    let start = Instant::now();
    let k = sampling.sparse;
    let diameter = representatives_diameter(distances, k);
    // Parts of a representative's own chain inside the eq. 10 ball around it are the
    // identity's basin: leaving them out keeps near-identity variants from filling the
    // enumeration (measured: on most kids they did, and only the identity remained).
    let options = options(
        distances,
        sampling,
        candidates,
        params.local_radius * sampling.sparse_radius,
    );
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
    minima.truncate(params.max_ranked.max(1));
    for a in &mut minima {
        refine(distances, a, refine_radius, params.distortion);
    }
    let identity: Vec<u32> = (0..k as u32).collect();
    minima.retain(|m| map_distance(distances, &m.images, &identity) > local_radius);
    // Each map is extended to the dense set, refined there and ranked by its dense
    // distortion: a partial swap (one pair of limbs exchanged, the rest fixed) distorts the
    // representatives hardly more than the reflection does, but its dense map tears and
    // folds where the swapped parts meet the fixed ones.
    let n = distances.len();
    let normals = vertex_normals(surface);
    let coarse = RankingScale::prefix(
        distances,
        sampling,
        params.dense.rank_samples.clamp(k.min(n), n),
        surface.triangles,
        &params.dense,
    );
    let rank = |mut map: Vec<u32>, outliers: Vec<bool>| -> Option<Ranked> {
        refine_dense(
            &coarse.distances,
            &coarse.hoods,
            &params.dense,
            &mut map,
            params.dense.sweeps,
        );
        let stationary = (0..map.len())
            .filter(|&p| {
                coarse.distances.get(p, map[p] as usize)
                    <= params.dense.identity_radius * coarse.radius
            })
            .count();
        if stationary as f64 > params.dense.identity_fraction * map.len() as f64 {
            return None;
        }
        let dense_distortion = local_distortion(&coarse.distances, &coarse.hoods, &map);
        let reversed_fraction =
            reversed_fraction(&coarse.triangles, &map, &sampling.points, surface, &normals);
        let folded = reversed_fraction.min(1.0 - reversed_fraction);
        Some(Ranked {
            images: map[..k].to_vec(),
            cost: dense_distortion * (1.0 + params.dense.fold_weight * folded),
            dense_distortion,
            dense_map: map,
            reversed_fraction,
            outliers,
        })
    };
    let mut ranked: Vec<Ranked> = minima
        .iter()
        .filter_map(|a| {
            // Images at the ranking scale: the nearest of its samples.
            let images: Vec<u32> = a.images.iter().map(|&i| coarse.owner[i as usize]).collect();
            rank(
                extend(&coarse.distances, &images, &a.outliers),
                a.outliers.clone(),
            )
        })
        .collect();
    // The seeds, restricted to the ranking scale, compete with the enumerated maps.
    let scale = coarse.distances.len();
    ranked.extend(
        seeds
            .iter()
            .filter(|seed| seed.len() == n && seed.iter().all(|&q| (q as usize) < n))
            .filter_map(|seed| {
                rank(
                    seed[..scale]
                        .iter()
                        .map(|&q| coarse.owner[q as usize])
                        .collect(),
                    vec![false; k],
                )
            }),
    );
    ranked.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    // Maps that refined into the same symmetry: keep the best of each.
    let mut kept: Vec<Ranked> = Vec::new();
    for r in ranked {
        if !kept
            .iter()
            .any(|q| map_distance(distances, &q.images, &r.images) <= local_radius)
        {
            kept.push(r);
        }
    }
    kept.insert(
        0,
        Ranked {
            images: identity.clone(),
            cost: 0.0,
            dense_distortion: 0.0,
            dense_map: (0..distances.len() as u32).collect(),
            reversed_fraction: 0.0,
            outliers: vec![false; k],
        },
    );
    kept.truncate(params.max_symmetries.max(1));
    // Carry each kept map from the ranking scale to the whole dense set.
    if coarse.distances.len() < n {
        let (fine_hoods, fine_triangles) =
            whole_dense_set(distances, sampling, surface, &params.dense);
        for r in kept.iter_mut().skip(1) {
            let mut map = carry(distances, &coarse, &r.dense_map);
            refine_dense(
                distances,
                &fine_hoods,
                &params.dense,
                &mut map,
                params.dense.final_sweeps,
            );
            r.reversed_fraction =
                reversed_fraction(&fine_triangles, &map, &sampling.points, surface, &normals);
            r.dense_distortion = local_distortion(distances, &fine_hoods, &map);
            // The representatives settle last among the dense samples near them by their
            // own distortion (the dense map's stress spreads their error over their
            // neighbours).
            let mut a = Assignment {
                images: map[..k].to_vec(),
                cost: 0.0,
                outliers: r.outliers.clone(),
            };
            refine(distances, &mut a, refine_radius, params.distortion);
            map[..k].copy_from_slice(&a.images);
            r.images = a.images;
            r.dense_map = map;
        }
    }
    let points = &sampling.points;
    let symmetries = kept
        .into_iter()
        .enumerate()
        .map(|(id, r)| Symmetry {
            id,
            kind: if id == 0 {
                SymmetryKind::Identity
            } else if r.reversed_fraction > 0.5 {
                SymmetryKind::Reflection
            } else {
                SymmetryKind::Other
            },
            distortion: r.cost,
            dense_distortion: r.dense_distortion,
            max_distortion: distortion_of(distances, &r.images, Distortion::Max) / diameter,
            pairs: r
                .images
                .iter()
                .enumerate()
                .map(|(i, &image)| (points[i], points[image as usize]))
                .collect(),
            images: r.images,
            dense_map: r.dense_map,
            reversed_fraction: r.reversed_fraction,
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

/// A candidate map after its dense refinement.
struct Ranked {
    images: Vec<u32>,
    cost: f64,
    dense_distortion: f64,
    dense_map: Vec<u32>,
    reversed_fraction: f64,
    /// The assignment's outliers: their images come from the dense map.
    outliers: Vec<bool>,
}

/// Per dense sample, the samples within the near, wide and step radii of it (itself left
/// out), nearest first.
struct Neighbourhoods {
    near: Vec<Vec<u32>>,
    wide: Vec<Vec<u32>>,
    step: Vec<Vec<u32>>,
}

impl Neighbourhoods {
    fn new(distances: &DistanceMatrix, dense_radius: f64, params: &DenseRefinement) -> Self {
        let n = distances.len();
        let within = |radius: f64, most: usize| -> Vec<Vec<u32>> {
            (0..n)
                .map(|p| {
                    let row = distances.row(p);
                    let mut list: Vec<u32> = (0..n as u32)
                        .filter(|&q| q as usize != p && row[q as usize] <= radius)
                        .collect();
                    list.sort_by(|&a, &b| row[a as usize].total_cmp(&row[b as usize]));
                    list.truncate(most);
                    list
                })
                .collect()
        };
        Self {
            near: within(params.near * dense_radius, usize::MAX),
            wide: within(params.wide * dense_radius, params.wide_count),
            step: within(params.step * dense_radius, usize::MAX),
        }
    }
}

/// The scale maps are ranked at: samples 0..m of the dense set, their distances, the
/// covering radius they achieve, neighbourhoods at that radius and the oriented triangles of
/// their Voronoi cells.
struct RankingScale {
    distances: DistanceMatrix,
    radius: f64,
    hoods: Neighbourhoods,
    triangles: Vec<[u32; 3]>,
    /// Per dense sample, the nearest of the m samples.
    owner: Vec<u32>,
}

impl RankingScale {
    /// The first `m` dense samples.
    fn prefix(
        distances: &DistanceMatrix,
        sampling: &Sampling,
        m: usize,
        triangles: &[[u32; 3]],
        params: &DenseRefinement,
    ) -> Self {
        let n = distances.len();
        let owner: Vec<u32> = (0..n)
            .map(|p| {
                let row = distances.row(p);
                (0..m as u32)
                    .min_by(|&a, &b| row[a as usize].total_cmp(&row[b as usize]))
                    .unwrap_or(0)
            })
            .collect();
        // The dense set's own covering radius plus the farthest a dense sample lies from its
        // owner bounds how far any vertex lies from the m samples.
        let radius = (0..n)
            .map(|p| distances.get(p, owner[p] as usize))
            .fold(0.0, f64::max)
            .max(sampling.dense_radius);
        let values = (0..m)
            .flat_map(|i| distances.row(i)[..m].to_vec())
            .collect();
        let prefix = DistanceMatrix::from_values(m, values);
        let nearest: Vec<u32> = sampling
            .nearest
            .iter()
            .map(|&c| owner[c as usize])
            .collect();
        Self {
            hoods: Neighbourhoods::new(&prefix, radius, params),
            distances: prefix,
            radius,
            triangles: oriented_cell_triangles(&nearest, triangles),
            owner,
        }
    }
}

/// Carries a map of the first m samples to the whole dense set: a sample keeps the image its
/// owner's map implies, chosen among the samples near the owner's image by its distances to
/// the nearest ranked samples and their images.
fn carry(distances: &DistanceMatrix, coarse: &RankingScale, map: &[u32]) -> Vec<u32> {
    const ANCHORS: usize = 8;
    let n = distances.len();
    let m = map.len();
    let reach = 2.0 * coarse.radius;
    (0..n)
        .map(|p| {
            if p < m {
                return map[p];
            }
            let row = distances.row(p);
            let mut anchors: Vec<usize> = (0..m).collect();
            if anchors.len() > ANCHORS {
                anchors.select_nth_unstable_by(ANCHORS, |&a, &b| row[a].total_cmp(&row[b]));
                anchors.truncate(ANCHORS);
            }
            let centre = map[coarse.owner[p] as usize] as usize;
            let centre_row = distances.row(centre);
            let mut best = (f64::INFINITY, centre as u32);
            for q in (0..n).filter(|&q| centre_row[q] <= reach) {
                let image_row = distances.row(q);
                let c: f64 = anchors
                    .iter()
                    .map(|&a| {
                        let e = row[a] - image_row[map[a] as usize];
                        e * e
                    })
                    .sum();
                if c < best.0 {
                    best = (c, q as u32);
                }
            }
            best.1
        })
        .collect()
}

/// Discrete local stress descent on the dense set (a GMDS step restricted to the samples):
/// each sample's image moves, one sample at a time, to the sample near it that best repeats
/// the sample's distances to its wide neighbours' images and to the anchors' images.
fn refine_dense(
    distances: &DistanceMatrix,
    neighbourhoods: &Neighbourhoods,
    params: &DenseRefinement,
    map: &mut [u32],
    sweeps: usize,
) {
    let n = map.len();
    let anchors = params.anchors.min(n);
    // Only samples whose neighbourhood moved in the last sweep are looked at in the next (the
    // anchors' weak pull is left out of that test).
    let mut active = vec![true; n];
    for _ in 0..sweeps {
        let mut next = vec![false; n];
        let mut moved = 0usize;
        for p in 0..n {
            if !active[p] {
                continue;
            }
            let wide = &neighbourhoods.wide[p];
            let anchor_scale = if anchors == 0 {
                0.0
            } else {
                params.anchor_weight * wide.len().max(1) as f64 / anchors as f64
            };
            let row = distances.row(p);
            let stress = |q: usize| -> f64 {
                let image_row = distances.row(q);
                let local: f64 = wide
                    .iter()
                    .map(|&j| {
                        let e = row[j as usize] - image_row[map[j as usize] as usize];
                        e * e
                    })
                    .sum();
                let global: f64 = (0..anchors)
                    .filter(|&a| a != p)
                    .map(|a| {
                        let e = row[a] - image_row[map[a] as usize];
                        e * e
                    })
                    .sum();
                local + anchor_scale * global
            };
            let current = map[p] as usize;
            let mut best = (stress(current), current);
            for &q in &neighbourhoods.step[current] {
                let c = stress(q as usize);
                if c < best.0 {
                    best = (c, q as usize);
                }
            }
            if best.1 != current {
                map[p] = best.1 as u32;
                moved += 1;
                next[p] = true;
                for &j in wide {
                    next[j as usize] = true;
                }
            }
        }
        if moved == 0 {
            break;
        }
        active = next;
    }
}

/// Mean relative distortion |d(p,q) − d(f(p),f(q))| / d(p,q) over neighbouring dense samples:
/// small for a map that is locally an isometry everywhere, large where it tears or folds.
fn local_distortion(
    distances: &DistanceMatrix,
    neighbourhoods: &Neighbourhoods,
    map: &[u32],
) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for (p, near) in neighbourhoods.near.iter().enumerate() {
        for &q in near {
            let d = distances.get(p, q as usize);
            if d > 0.0 {
                sum += (d - distances.get(map[p] as usize, map[q as usize] as usize)).abs() / d;
                count += 1;
            }
        }
    }
    if count == 0 { 0.0 } else { sum / count as f64 }
}

/// Candidate images per representative, the representative itself first when absent: its
/// clusters' images, less those within `basin` of it (other than itself).
fn options(
    distances: &DistanceMatrix,
    sampling: &Sampling,
    candidates: &Candidates,
    basin: f64,
) -> Vec<Vec<u32>> {
    (0..sampling.sparse)
        .map(|r| {
            let mut o: Vec<u32> = candidates.clusters[r]
                .iter()
                .map(|c| c.image)
                .filter(|&i| i == r as u32 || distances.get(r, i as usize) > basin)
                .collect();
            if !o.contains(&(r as u32)) {
                o.insert(0, r as u32);
            }
            o
        })
        .collect()
}

/// A complete assignment and its ranking cost (absolute units).
#[derive(Debug, Clone)]
struct Assignment {
    images: Vec<u32>,
    cost: f64,
    /// Representatives left out of the cost (unassigned during the enumeration and filled
    /// at its leaf): their pairs, spoilt by a glued contact, neither rank the map nor steer
    /// its refinement and dense extension.
    outliers: Vec<bool>,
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
    let max_stationary = (params.max_stationary.clamp(0.0, 1.0) * k as f64).floor() as usize;
    let n = distances.len();
    let mut state = Enumeration {
        max_stationary,
        fill_samples: params.dense.rank_samples.clamp(k.min(n), n),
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
    state.descend(0, 0.0, 0.0, 0, 0);
    let mut found = std::mem::take(&mut state.found);
    found.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    found.truncate(params.max_assignments);
    found
}

/// An unassigned representative during the enumeration ([`SearchParams::max_free`]).
const FREE: u32 = u32::MAX - 1;

struct Enumeration<'a> {
    max_stationary: usize,
    /// Unassigned representatives are filled from dense samples `0..fill_samples`.
    fill_samples: usize,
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
    /// Assigns `order[depth]`, given the partial squared sum and max so far, how many
    /// representatives stay where they are and how many are left unassigned.
    fn descend(&mut self, depth: usize, squares: f64, max: f64, stationary: usize, free: usize) {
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
            // The cost is over the assigned representatives' pairs only, so it is known
            // before the unassigned ones are filled.
            let kept = self.order.len() - free;
            let counted = (kept * kept.saturating_sub(1) / 2).max(1) as f64;
            let cost = match self.params.distortion {
                Distortion::Max => max,
                Distortion::Rms => (squares / counted).sqrt(),
            };
            if cost > self.bound {
                self.stats.nodes_pruned += 1;
                return;
            }
            let images = if free == 0 {
                self.images.clone()
            } else {
                match self.fill(stationary) {
                    Some(images) => images,
                    None => return,
                }
            };
            let outliers = self.images.iter().map(|&i| i == FREE).collect();
            self.found.push(Assignment {
                images,
                cost,
                outliers,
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
            let still = stationary + usize::from(image == r as u32);
            if still > self.max_stationary {
                self.stats.nodes_pruned += 1;
                continue;
            }
            let (mut s, mut m) = (squares, max);
            for &q in self.order[..depth]
                .iter()
                .filter(|&&q| self.images[q] != FREE)
            {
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
            self.descend(depth + 1, s, m, still, free);
            self.images[r] = u32::MAX;
        }
        // Left unassigned: no terms, so the bound so far still holds.
        if free < self.params.max_free {
            self.images[r] = FREE;
            self.descend(depth + 1, squares, max, stationary, free + 1);
            self.images[r] = u32::MAX;
        }
    }

    /// The complete assignment: each unassigned representative takes the dense sample (among
    /// the first `fill_samples`, unused) whose distances to the images so far best repeat its
    /// own distances to their representatives. None when that keeps too many representatives
    /// in place.
    fn fill(&self, stationary: usize) -> Option<Vec<u32>> {
        let k = self.images.len();
        let mut images = self.images.clone();
        let mut still = stationary;
        for r in 0..k {
            if images[r] != FREE {
                continue;
            }
            let mut best = (f64::INFINITY, FREE);
            for y in 0..self.fill_samples as u32 {
                if images.contains(&y) {
                    continue;
                }
                let c: f64 = (0..k)
                    .filter(|&q| q != r && images[q] != FREE)
                    .map(|q| {
                        let e = self.distances.get(r, q)
                            - self.distances.get(y as usize, images[q] as usize);
                        e * e
                    })
                    .sum();
                if c < best.0 {
                    best = (c, y);
                }
            }
            images[r] = best.1;
            still += usize::from(best.1 == r as u32);
        }
        (still <= self.max_stationary).then_some(images)
    }
}

/// The distortion of a complete assignment in absolute units.
fn distortion_of(distances: &DistanceMatrix, images: &[u32], kind: Distortion) -> f64 {
    inlier_distortion(distances, images, &vec![false; images.len()], kind)
}

/// The distortion over the pairs of representatives that are not `outliers`.
fn inlier_distortion(
    distances: &DistanceMatrix,
    images: &[u32],
    outliers: &[bool],
    kind: Distortion,
) -> f64 {
    let k = images.len();
    let kept = outliers.iter().filter(|&&o| !o).count();
    let (mut squares, mut max) = (0.0, 0.0f64);
    for i in (0..k).filter(|&i| !outliers[i]) {
        for j in (i + 1..k).filter(|&j| !outliers[j]) {
            let e =
                (distances.get(i, j) - distances.get(images[i] as usize, images[j] as usize)).abs();
            squares += e * e;
            max = max.max(e);
        }
    }
    match kind {
        Distortion::Max => max,
        Distortion::Rms => (squares / (kept * kept.saturating_sub(1) / 2).max(1) as f64).sqrt(),
    }
}

/// Coordinate descent: each representative's image moves to the dense sample within
/// `radius` of it that lowers the distortion most, over the inliers' pairs (an outlier
/// stays); two sweeps.
fn refine(distances: &DistanceMatrix, a: &mut Assignment, radius: f64, kind: Distortion) {
    let k = a.images.len();
    let n = distances.len();
    for _ in 0..2 {
        for r in (0..k).filter(|&r| !a.outliers[r]) {
            let current = a.images[r] as usize;
            let local = |image: usize, images: &[u32]| -> f64 {
                (0..k)
                    .filter(|&q| q != r && !a.outliers[q])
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
    a.cost = inlier_distortion(distances, &a.images, &a.outliers, kind);
}

/// eq. 9 on the representatives: max_i d(f(x_i), g(x_i)).
fn map_distance(distances: &DistanceMatrix, f: &[u32], g: &[u32]) -> f64 {
    f.iter()
        .zip(g)
        .map(|(&a, &b)| distances.get(a as usize, b as usize))
        .fold(0.0, f64::max)
}

/// The coarse dense map: each dense sample p goes to the sample q minimising
/// Σ_i (d(p, x_i) − d(q, f(x_i)))², its distance signature to the representatives.
fn extend(distances: &DistanceMatrix, images: &[u32], outliers: &[bool]) -> Vec<u32> {
    let n = distances.len();
    let anchors: Vec<(usize, u32)> = images
        .iter()
        .enumerate()
        .filter(|&(r, _)| !outliers[r])
        .map(|(r, &f)| (r, f))
        .collect();
    let k = anchors.len();
    // Columns of the signatures, contiguous per sample.
    let source: Vec<f64> = (0..n)
        .flat_map(|p| anchors.iter().map(move |&(i, _)| (p, i)))
        .map(|(p, i)| distances.get(p, i))
        .collect();
    let target: Vec<f64> = (0..n)
        .flat_map(|q| anchors.iter().map(move |&(_, f)| (q, f)))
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
fn oriented_cell_triangles(nearest: &[u32], triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    for t in triangles {
        let c = t.map(|v| nearest[v as usize]);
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
    points: &[u32],
    surface: Surface<'_>,
    normals: &[[f64; 3]],
) -> f64 {
    let sign = |cells: [u32; 3]| -> f64 {
        let v = cells.map(|c| points[c as usize] as usize);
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
    pub(crate) type Demo = (
        Vec<[f64; 3]>,
        Vec<[u32; 3]>,
        Vec<u32>,
        diffsym_laplacian::Operators,
        diffsym_eigensolver::Eigenbasis,
    );

    pub(crate) fn demo() -> Demo {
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
        let errors_of = |s: &Symmetry| -> Vec<f64> {
            s.pairs
                .iter()
                .map(|&(vertex, image)| embedding.distance(image, mirror[vertex as usize]))
                .collect()
        };
        let errors = errors_of(best);
        assert!(
            errors.iter().all(|&e| e <= 3.0 * radius),
            "{errors:?} (radius {radius})"
        );
        assert!(
            errors.iter().filter(|&&e| e <= radius).count() >= 6,
            "{errors:?} (radius {radius})"
        );
        // Below the first map that is not the mirror (measured: 0.068 against 0.089, a
        // sign-flip seed that mirrors half the figure; 0.072 against 0.118 without the seeds).
        let other = symmetries[2..]
            .iter()
            .find(|s| errors_of(s).iter().any(|&e| e > 3.0 * radius))
            .expect("a map that is not the mirror");
        assert!(best.distortion * 1.2 < other.distortion, "{symmetries:?}");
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

    #[test]
    fn an_unassigned_representatives_pairs_leave_the_cost() {
        // Five points on a line, reversed by i -> 4 - i; a glue-like shortcut brings the
        // middle point (its own mirror image) 0.5 from point 0 instead of 2.
        let mut values: Vec<f64> = (0..25)
            .map(|k| ((k / 5) as f64 - (k % 5) as f64).abs())
            .collect();
        values[2 * 5] = 0.5;
        values[2] = 0.5;
        let d = DistanceMatrix::from_values(5, values);
        let reversal = [4, 3, 2, 1, 0];
        assert!(distortion_of(&d, &reversal, Distortion::Rms) > 0.5);
        let options: Vec<Vec<u32>> = (0..5).map(|_| (0..5).collect()).collect();
        let cheapest = |max_free: usize| -> Assignment {
            let params = SearchParams {
                max_free,
                ..Default::default()
            };
            let mut stats = SearchStats::default();
            enumerate(&d, &options, &params, 10.0, &mut stats, Instant::now())
                .into_iter()
                .next()
                .expect("an assignment within the bound")
        };
        // Every representative assigned: the shortcut's two pairs cost the reversal.
        let all = cheapest(0);
        assert!(all.cost > 0.5, "{all:?}");
        assert!(all.outliers.iter().all(|&o| !o));
        // One may stay unassigned: the reversal of the other four, at no cost, the middle
        // point marked an outlier (its filled image counts for nothing).
        let one = cheapest(1);
        assert_eq!(one.cost, 0.0, "{one:?}");
        assert_eq!(one.outliers, [false, false, true, false, false]);
        for r in [0, 1, 3, 4] {
            assert_eq!(one.images[r], reversal[r], "{one:?}");
        }
        assert_eq!(
            inlier_distortion(&d, &one.images, &one.outliers, Distortion::Rms),
            0.0
        );
    }
}
