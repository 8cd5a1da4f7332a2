//! Distance stage of diffsym: the metric d_X that every later stage samples, matches and
//! searches with, on the unit-area mesh (DESIGN.md §3).
//!
//! # Layout
//!
//! * [`diffusion`]: the diffusion embedding Ψ_t(x) = (e^{-λ_i t} φ_i(x))_{i≥1} and the
//!   diffusion distance d_t(x, y) = ‖Ψ_t(x) − Ψ_t(y)‖ (paper eq. 4), between vertices and,
//!   by barycentric interpolation of φ, exactly between any two surface points; several
//!   times combine into one multi-scale metric.
//! * [`geodesic`]: the alternative metric, surface geodesic distance by the heat method
//!   (Crane et al. 2013) on the cotangent operators of the mesh's intrinsic Delaunay
//!   triangulation, with Crane et al.'s t = h²: on the extrinsic operators of meshes with non-Delaunay
//!   edges the heat goes negative and some fields under-read by 20-35 %.
//! * [`cache`]: [`DistanceCache`], one front for both metrics: distance rows (one source to
//!   every vertex) computed on demand and memoised within a memory bound, plus direct
//!   vertex-pair distances where the metric has them cheaply.

#![warn(missing_docs)]

pub mod cache;
pub mod diffusion;
pub mod geodesic;

pub use cache::{CacheParams, CacheStats, DistanceCache, DistanceMatrix, Metric};
pub use diffusion::{DiffusionEmbedding, DiffusionParams, TimeScale};
pub use geodesic::{HeatGeodesic, HeatParams};

/// Which metric a stage measures with (DESIGN.md §1: diffusion by default, geodesic as the
/// alternative the paper compares against).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum MetricKind {
    /// Diffusion distance d_t (eq. 4), possibly over several t.
    #[default]
    Diffusion,
    /// Surface geodesic distance (heat method).
    Geodesic,
}

impl std::fmt::Display for MetricKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            MetricKind::Diffusion => "diffusion",
            MetricKind::Geodesic => "geodesic",
        })
    }
}

impl std::str::FromStr for MetricKind {
    type Err = DistanceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "diffusion" => Ok(MetricKind::Diffusion),
            "geodesic" => Ok(MetricKind::Geodesic),
            other => Err(DistanceError::BadParams(format!(
                "unknown metric {other:?} (expected diffusion or geodesic)"
            ))),
        }
    }
}

/// A point on the surface: a triangle of the cleaned mesh and barycentric weights of its
/// three corners (non-negative, summing to 1), as GMDS and the dense maps use them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// Index of the triangle in the cleaned mesh.
    pub face: u32,
    /// Weights of the triangle's corners, in the triangle's order.
    pub barycentric: [f64; 3],
}

/// Why a distance could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum DistanceError {
    /// The parameters contradict each other or the inputs.
    #[error("invalid distance parameters: {0}")]
    BadParams(String),
    /// The eigenbasis does not belong to this mesh or has too few pairs.
    #[error(
        "eigenbasis has {vectors} rows and {pairs} pairs; need {vertices} rows and at least 2 pairs"
    )]
    BadBasis {
        /// Rows of the eigenvector matrix.
        vectors: usize,
        /// Eigenpairs in the basis.
        pairs: usize,
        /// Vertices of the mesh.
        vertices: usize,
    },
    /// A sparse factorisation of the heat method failed.
    #[error("heat-method factorisation failed: {0}")]
    Factorization(String),
}
