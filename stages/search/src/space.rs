//! The symmetry space (paper sec. 3.3, fig. 5-6): many candidate maps of the
//! representatives, each with its distortion, and the matrix of their pairwise distances
//! d_Π(f, g) = max_i d(f(x_i), g(x_i)) (eq. 9), for a picture of the space (classical MDS of
//! the matrix, coloured by distortion) in which the symmetries are the local minima
//! (eq. 10-11).
//!
//! The maps are the search's admissible assignments (the same candidates, the same pruning,
//! the identity's basin left out) at a larger ε, so that besides the local minima their
//! neighbours fill the picture; the identity is always the first map.

use std::time::Instant;

use diffsym_distance::DistanceMatrix;
use diffsym_matcher::Candidates;
use diffsym_sampler::Sampling;

use crate::{Distortion, SearchParams, SearchStats, distortion_of, enumerate, map_distance};

/// How many maps to sample and at what distortion; `Default` gives a few hundred maps on the
/// shared meshes and the demo figure.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceParams {
    /// ε of the sampling, relative to the representatives' diameter (the search's is 0.1):
    /// assignments with distortion at most ε are kept.
    pub epsilon: f64,
    /// Fewest maps wanted: ε is doubled (at most `epsilon_doublings` times) until that many
    /// fit or a budget stops the enumeration.
    pub min_maps: usize,
    /// See `min_maps`.
    pub epsilon_doublings: usize,
    /// Most maps returned (the lowest distortion first, the identity always among them).
    pub max_maps: usize,
}

impl Default for SpaceParams {
    fn default() -> Self {
        Self {
            epsilon: 0.3,
            min_maps: 150,
            epsilon_doublings: 3,
            max_maps: 400,
        }
    }
}

impl SpaceParams {
    /// The space at exactly `epsilon` (never doubled), as each panel of an ε sweep (fig. 6)
    /// needs: a small ε then shows its few maps instead of borrowing a larger ε's.
    pub fn exactly(epsilon: f64) -> Self {
        Self {
            epsilon,
            epsilon_doublings: 0,
            ..Self::default()
        }
    }
}

/// One sampled map of the representatives.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaceMap {
    /// Per representative, the index (into the dense set) of its image.
    pub images: Vec<u32>,
    /// The same as cleaned-mesh vertices: (representative, image).
    pub pairs: Vec<(u32, u32)>,
    /// The search's distortion ([`SearchParams::distortion`]) relative to the
    /// representatives' diameter.
    pub distortion: f64,
    /// L∞ distortion (eq. 6) relative to the representatives' diameter.
    pub max_distortion: f64,
    /// No other sampled map within the eq. 10 ball ([`SearchParams::local_radius`] sparse
    /// covering radii) has a lower distortion (eq. 11).
    pub local_minimum: bool,
}

/// Sampled maps and their pairwise distances.
#[derive(Debug, Clone, PartialEq)]
pub struct SymmetrySpace {
    /// The identity first, then by increasing distortion.
    pub maps: Vec<SpaceMap>,
    /// Row-major m × m matrix of eq. 9 between the maps (m = `maps.len()`), relative to the
    /// representatives' diameter: symmetric, zero on the diagonal.
    pub distances: Vec<f64>,
    /// ε finally used, relative to the representatives' diameter.
    pub epsilon: f64,
    /// Counters of the enumeration.
    pub stats: SearchStats,
}

impl SymmetrySpace {
    /// d_Π between maps `i` and `j` (eq. 9), relative to the representatives' diameter.
    pub fn distance(&self, i: usize, j: usize) -> f64 {
        self.distances[i * self.maps.len() + j]
    }

    /// The distance matrix as a dense matrix, the form classical MDS takes.
    pub fn matrix(&self) -> faer::Mat<f64> {
        let m = self.maps.len();
        faer::Mat::from_fn(m, m, |i, j| self.distance(i, j))
    }
}

/// Samples the symmetry space of one mesh (sec. 3.3): the admissible assignments of the
/// search (`params`) at distortion at most `space.epsilon`, the identity added, and their
/// eq. 9 distances.
pub fn symmetry_space(
    distances: &DistanceMatrix,
    sampling: &Sampling,
    candidates: &Candidates,
    params: &SearchParams,
    space: &SpaceParams,
) -> SymmetrySpace {
    let start = Instant::now();
    let k = sampling.sparse;
    let diameter = (0..k)
        .flat_map(|i| (0..k).map(move |j| (i, j)))
        .map(|(i, j)| distances.get(i, j))
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let options = crate::options(
        distances,
        sampling,
        candidates,
        params.local_radius * sampling.sparse_radius,
    );
    let enumeration = SearchParams {
        max_assignments: space.max_maps.max(1),
        ..params.clone()
    };
    let mut stats = SearchStats::default();
    let mut epsilon = space.epsilon;
    let mut found;
    let mut doublings = 0;
    loop {
        found = enumerate(
            distances,
            &options,
            &enumeration,
            epsilon * diameter,
            &mut stats,
            start,
        );
        if found.len() >= space.min_maps
            || doublings >= space.epsilon_doublings
            || stats.budget_hit.is_some()
        {
            break;
        }
        doublings += 1;
        epsilon *= 2.0;
    }
    stats.epsilon = epsilon;
    stats.assignments = found.len();
    let identity: Vec<u32> = (0..k as u32).collect();
    let mut images: Vec<(f64, Vec<u32>)> = found
        .into_iter()
        .filter(|a| a.images != identity)
        .map(|a| (a.cost, a.images))
        .collect();
    images.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
    images.dedup_by(|a, b| a.1 == b.1);
    images.truncate(space.max_maps.max(1) - 1);
    images.insert(0, (0.0, identity));
    let m = images.len();
    let mut matrix = vec![0.0; m * m];
    for i in 0..m {
        for j in i + 1..m {
            let d = map_distance(distances, &images[i].1, &images[j].1) / diameter;
            matrix[i * m + j] = d;
            matrix[j * m + i] = d;
        }
    }
    let local_radius = params.local_radius * sampling.sparse_radius / diameter;
    let points = &sampling.points;
    let maps = (0..m)
        .map(|g| {
            let (cost, ref map) = images[g];
            SpaceMap {
                pairs: map
                    .iter()
                    .enumerate()
                    .map(|(i, &image)| (points[i], points[image as usize]))
                    .collect(),
                distortion: cost / diameter,
                max_distortion: distortion_of(distances, map, Distortion::Max) / diameter,
                local_minimum: !(0..m)
                    .any(|f| f != g && images[f].0 < cost && matrix[f * m + g] <= local_radius),
                images: map.clone(),
            }
        })
        .collect();
    stats.seconds = start.elapsed().as_secs_f64();
    tracing::debug!(
        maps = m,
        epsilon,
        nodes_visited = stats.nodes_visited,
        seconds = stats.seconds,
        "symmetry space"
    );
    SymmetrySpace {
        maps,
        distances: matrix,
        epsilon,
        stats,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coarse::{CoarseParams, coarse_symmetries};
    use diffsym_sampler::SamplingParams;
    use faer::Par;

    /// The coarse chain on the demo figure at 400 dense samples, with its exact mirror map.
    fn demo_coarse() -> (crate::coarse::Coarse, Vec<u32>) {
        let (positions, triangles, mirror, operators, basis) = crate::tests::demo();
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
        (coarse, mirror)
    }

    #[test]
    fn the_demo_figures_space_holds_the_identity_and_its_mirror_at_a_distance() {
        let (coarse, mirror) = demo_coarse();
        let space = symmetry_space(
            &coarse.distances,
            &coarse.sampling,
            &coarse.candidates,
            &CoarseParams::default().search,
            &SpaceParams::default(),
        );
        let m = space.maps.len();
        assert!(m >= 150, "{m} maps at ε {}", space.epsilon);
        assert!(m <= SpaceParams::default().max_maps);
        assert_eq!(space.distances.len(), m * m);
        for i in 0..m {
            assert_eq!(space.distance(i, i), 0.0);
            for j in 0..m {
                assert_eq!(space.distance(i, j), space.distance(j, i));
                assert!(space.distance(i, j) <= 1.0 + 1e-12);
            }
        }
        // eq. 9 is a metric: the triangle inequality holds on a sample of triples.
        for i in (0..m).step_by(7) {
            for j in (0..m).step_by(11) {
                for l in (0..m).step_by(13) {
                    assert!(
                        space.distance(i, l) <= space.distance(i, j) + space.distance(j, l) + 1e-12
                    );
                }
            }
        }
        let identity = &space.maps[0];
        assert_eq!(identity.distortion, 0.0);
        assert!(identity.local_minimum);
        assert!(
            identity
                .images
                .iter()
                .enumerate()
                .all(|(r, &i)| i == r as u32)
        );
        // Distortions ascend after the identity and stay within the ε used.
        assert!(
            space.maps[1..]
                .windows(2)
                .all(|w| w[0].distortion <= w[1].distortion)
        );
        assert!(
            space
                .maps
                .iter()
                .all(|s| s.distortion <= space.epsilon + 1e-12)
        );
        // The mirror is among the maps: every representative within three dense covering
        // radii of its mirror image; it is a local minimum (eq. 11) far from the identity and
        // among the cheapest (measured: 400 maps at ε 0.3, the mirror map 1, at d_Π 1.0 from
        // the identity, 10 local minima).
        let embedding = coarse.cache.embedding().unwrap();
        let radius = coarse.sampling.dense_radius;
        let mirrored = space
            .maps
            .iter()
            .position(|s| {
                s.pairs.iter().all(|&(vertex, image)| {
                    embedding.distance(image, mirror[vertex as usize]) <= 3.0 * radius
                })
            })
            .expect("the mirror among the sampled maps");
        assert!(mirrored <= 3, "the mirror is map {mirrored}");
        assert!(space.maps[mirrored].local_minimum);
        let minima = space.maps.iter().filter(|s| s.local_minimum).count();
        assert!((2..=40).contains(&minima), "{minima} local minima");
        assert!(
            space.distance(0, mirrored) > 0.3,
            "{}",
            space.distance(0, mirrored)
        );
        let matrix = space.matrix();
        assert_eq!(matrix.nrows(), m);
        assert_eq!(matrix[(1, 0)], space.distance(1, 0));
    }

    #[test]
    fn an_exact_epsilon_is_never_doubled_and_a_larger_one_holds_more_maps() {
        let (coarse, _) = demo_coarse();
        let counts: Vec<usize> = [0.05, 0.1, 0.3]
            .into_iter()
            .map(|epsilon| {
                let space = symmetry_space(
                    &coarse.distances,
                    &coarse.sampling,
                    &coarse.candidates,
                    &CoarseParams::default().search,
                    &SpaceParams::exactly(epsilon),
                );
                assert_eq!(space.epsilon, epsilon, "not doubled");
                assert!(space.maps.iter().all(|s| s.distortion <= epsilon + 1e-12));
                space.maps.len()
            })
            .collect();
        // Every map under a smaller ε is admissible under a larger one (fig. 6: more maps
        // appear as ε grows); 0.05 holds fewer than the 150 the default would double for.
        assert!(counts.windows(2).all(|w| w[0] <= w[1]), "{counts:?}");
        assert!(counts[0] < counts[2], "{counts:?}");
        assert!(counts[0] < SpaceParams::default().min_maps, "{counts:?}");
    }
}
