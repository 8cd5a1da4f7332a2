//! Mesh in, eigenbasis out: the Laplacian and eigensolver stages behind the cache.

use std::time::Instant;

use diffsym_eigensolver::{EigenError, EigenParams, Eigenbasis};
use diffsym_laplacian::{LaplacianError, Operators};
use diffsym_loader::Mesh;
use faer::Par;

use crate::cache::{CacheError, EigenbasisCache, Lookup, cache_key};

/// Where an eigenbasis came from.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CacheOutcome {
    /// No cache was given.
    Disabled,
    /// Read from a valid cache file.
    Hit,
    /// Solved and stored.
    Miss,
    /// A cache file failed validation, was deleted, and the basis was solved again.
    Recomputed { reason: String },
}

/// The spectral description of one mesh.
#[derive(Debug)]
pub struct Spectrum {
    /// L and A of the unit-area mesh.
    pub operators: Operators,
    /// The k smallest eigenpairs.
    pub basis: Eigenbasis,
    /// Whether the cache served it.
    pub cache: CacheOutcome,
    /// Seconds in operator assembly.
    pub laplacian_seconds: f64,
    /// Seconds in the eigensolve, or in reading the cache on a hit.
    pub eigen_seconds: f64,
}

/// Why a spectrum could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum SpectrumError {
    /// Operator assembly failed.
    #[error("laplacian: {0}")]
    Laplacian(#[from] LaplacianError),
    /// The eigensolve failed.
    #[error("eigensolver: {0}")]
    Eigen(#[from] EigenError),
    /// The basis was computed but could not be cached.
    #[error("cache: {0}")]
    Cache(#[from] CacheError),
}

/// Builds the operators of `mesh` and its eigenbasis, reading and filling `cache` when given.
pub fn compute_spectrum(
    mesh: &Mesh,
    params: &EigenParams,
    cache: Option<&EigenbasisCache>,
    par: Par,
) -> Result<Spectrum, SpectrumError> {
    let start = Instant::now();
    let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles)?;
    let laplacian_seconds = start.elapsed().as_secs_f64();
    let mut spectrum = eigenbasis_through_cache(mesh, operators, params, cache, par)?;
    spectrum.laplacian_seconds = laplacian_seconds;
    Ok(spectrum)
}

/// The eigenbasis of `mesh` from its `operators`: read from `cache` when it holds a valid one,
/// else solved (and stored when a cache is given). `laplacian_seconds` is left at 0.
pub fn eigenbasis_through_cache(
    mesh: &Mesh,
    operators: Operators,
    params: &EigenParams,
    cache: Option<&EigenbasisCache>,
    par: Par,
) -> Result<Spectrum, SpectrumError> {
    let start = Instant::now();
    let done = |operators, basis, cache: CacheOutcome, start: Instant| Spectrum {
        operators,
        basis,
        cache,
        laplacian_seconds: 0.0,
        eigen_seconds: start.elapsed().as_secs_f64(),
    };
    let Some(cache) = cache else {
        let basis = diffsym_eigensolver::solve(&operators, params, par)?;
        return Ok(done(operators, basis, CacheOutcome::Disabled, start));
    };
    let key = cache_key(mesh, params);
    let outcome = match cache.load(&key, mesh) {
        Lookup::Hit(basis) => return Ok(done(operators, *basis, CacheOutcome::Hit, start)),
        Lookup::Miss => CacheOutcome::Miss,
        Lookup::Corrupt(reason) => CacheOutcome::Recomputed { reason },
    };
    let basis = diffsym_eigensolver::solve(&operators, params, par)?;
    cache.store(&key, mesh, &operators.mass, params, &basis)?;
    Ok(done(operators, basis, outcome, start))
}
