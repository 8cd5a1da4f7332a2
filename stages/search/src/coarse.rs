//! The coarse-symmetry chain in one call, for callers that want it whole (benches, tests,
//! the CLI): distance cache → sampler → histogram matcher → branch-and-bound, from a mesh's
//! operators and eigenbasis. The pipeline runs the same stages one by one.

use std::time::Instant;

use diffsym_distance::{
    CacheParams, DiffusionEmbedding, DiffusionParams, DistanceCache, DistanceError, DistanceMatrix,
    HeatGeodesic, HeatParams, MetricKind,
};
use diffsym_eigensolver::Eigenbasis;
use diffsym_laplacian::Operators;
use diffsym_matcher::{Candidates, MatcherParams};
use diffsym_sampler::{Sampling, SamplingError, SamplingParams};
use faer::Par;

use crate::spectral::{SignFlipParams, SpectralError, sign_flip_maps};
use crate::{SearchParams, SearchResult, Surface};

/// Every parameter of the coarse chain; `Default` is the project's measured choice.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CoarseParams {
    /// Which metric the chain measures with.
    pub metric: MetricKind,
    /// Diffusion times (diffusion metric).
    pub diffusion: DiffusionParams,
    /// Heat method (geodesic metric).
    pub heat: HeatParams,
    /// Memory bound of the distance rows.
    pub cache: CacheParams,
    /// Dense and sparse sizes.
    pub sampling: SamplingParams,
    /// Histograms, δ and ε.
    pub matcher: MatcherParams,
    /// Distortion, ε, budgets.
    pub search: SearchParams,
    /// The spectral sign-flip seeds of the search.
    pub sign_flips: SignFlipParams,
}

/// Why the coarse chain failed.
#[derive(Debug, thiserror::Error)]
pub enum CoarseError {
    /// The distance stage could not be set up.
    #[error(transparent)]
    Distance(#[from] DistanceError),
    /// The sampler rejected its input.
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    /// The sign-flip seeds could not be read off the eigenbasis.
    #[error(transparent)]
    Spectral(#[from] SpectralError),
}

/// Seconds per stage of the coarse chain.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CoarseTimings {
    /// Building the metric (embedding, or the heat method's factorisations).
    pub distance: f64,
    /// Farthest point sampling.
    pub sampler: f64,
    /// Dense distance matrix, histograms and candidates.
    pub matcher: f64,
    /// Sign-flip seeds, branch-and-bound, refinement, dense extension.
    pub search: f64,
}

/// Everything the coarse chain produced, for the stages after it (GMDS) and for reports.
#[derive(Debug)]
pub struct Coarse {
    /// The metric, with its memoised rows.
    pub cache: DistanceCache,
    /// Dense samples and representatives.
    pub sampling: Sampling,
    /// Distances among the dense samples.
    pub distances: DistanceMatrix,
    /// Candidate clusters of every representative.
    pub candidates: Candidates,
    /// Ranked symmetries and search counters.
    pub result: SearchResult,
    /// Seconds per stage.
    pub timings: CoarseTimings,
}

/// The distance stage: the metric `params.metric` names (diffusion embedding or heat-method
/// geodesics) behind a memoising cache.
pub fn distance_cache(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    operators: &Operators,
    basis: &Eigenbasis,
    params: &CoarseParams,
    par: Par,
) -> Result<DistanceCache, DistanceError> {
    Ok(match params.metric {
        MetricKind::Diffusion => DistanceCache::diffusion(
            DiffusionEmbedding::new(basis, &params.diffusion)?,
            &params.cache,
        ),
        MetricKind::Geodesic => DistanceCache::geodesic(
            HeatGeodesic::new(positions, triangles, operators, &params.heat, par)?,
            &params.cache,
        ),
    })
}

/// The search's spectral seeds ([`sign_flip_maps`]) with the search's own identity test.
pub fn sign_flip_seeds(
    basis: &Eigenbasis,
    sampling: &Sampling,
    distances: &DistanceMatrix,
    params: &CoarseParams,
) -> Result<Vec<Vec<u32>>, SpectralError> {
    sign_flip_maps(
        basis.vectors.as_ref(),
        sampling,
        distances,
        params.search.dense.identity_radius,
        params.search.dense.identity_fraction,
        &params.sign_flips,
    )
}

/// Runs distance cache → sampler → matcher → search on one mesh. `positions` and
/// `triangles` are the cleaned mesh's (positions in input units), `operators` and `basis`
/// its Laplacian and eigenbasis.
pub fn coarse_symmetries(
    positions: &[[f64; 3]],
    triangles: &[[u32; 3]],
    operators: &Operators,
    basis: &Eigenbasis,
    params: &CoarseParams,
    par: Par,
) -> Result<Coarse, CoarseError> {
    let mut timings = CoarseTimings::default();
    let clock = Instant::now();
    let mut cache = distance_cache(positions, triangles, operators, basis, params, par)?;
    timings.distance = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let sampling =
        diffsym_sampler::farthest_point_sampling(&mut cache, &operators.mass, &params.sampling)?;
    timings.sampler = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let distances = cache.matrix(&sampling.points);
    let candidates = diffsym_matcher::candidates(&distances, &sampling, &params.matcher);
    timings.matcher = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let seeds = sign_flip_seeds(basis, &sampling, &distances, params)?;
    let result = crate::search(
        &distances,
        &sampling,
        &candidates,
        &seeds,
        Surface {
            positions,
            triangles,
        },
        &params.search,
    );
    timings.search = clock.elapsed().as_secs_f64();
    Ok(Coarse {
        cache,
        sampling,
        distances,
        candidates,
        result,
        timings,
    })
}
