//! The reporter stage of diffsym: what a person reads about each mesh's symmetries, as data
//! (local asymmetry, reflection planes, the symmetry space) and as files (coloured PLY, PNG
//! pictures, one `report.html` per run).
//!
//! Every function here is pure or writes one file atomically (a temporary file in the same
//! folder, renamed over the target); none starts threads. Parallelism, where a computation
//! has any, is the caller's `Par` budget.
//!
//! # Layout
//!
//! * [`asymmetry`]: local asymmetry per vertex (eq. 8) of a dense map against the dense
//!   samples, and the global asymmetry, its maximum (the distortion of eq. 6).
//! * [`plane`]: the extrinsic reflection plane fitted by PCA to the midpoints of matched
//!   pairs (fig. 4), the pairs' RMS distance from mirror images, angles between planes and
//!   to the plane of the ground truth's pairs.
//! * [`mds`]: classical multidimensional scaling of a distance matrix into R² (sec. 3.3,
//!   the symmetry space of fig. 5-6).
//! * [`colour`]: vertex colours: the asymmetry heat map and a colour function invariant
//!   under a map, so symmetric parts share a colour (fig. 1).
//! * [`ply`]: binary little-endian PLY of a mesh with per-vertex RGB.
//! * [`render`]: a small z-buffered orthographic renderer (shaded, vertex colours, a few
//!   views, a caption) and the PNG encoder.
//! * [`plots`]: the symmetry-space picture (points coloured by distortion over an
//!   interpolated background, one panel per ε) and the Princeton error curves.
//! * [`html`]: the run's `report.html`: one static page of tables, thumbnails and links.
//! * [`ReportError`]: what can go wrong, naming the file or the input at fault.

#![warn(missing_docs)]

pub mod asymmetry;
pub mod colour;
pub mod html;
pub mod mds;
pub mod plane;
pub mod plots;
pub mod ply;
pub mod render;

mod atomic;
mod font;

pub use asymmetry::{LocalAsymmetry, MapImages, local_asymmetry, sample_diameter};
pub use mds::{MdsEmbedding, classical_mds};
pub use plane::{ReflectionPlane, angle_to_true_plane, fit_reflection_plane, plane_angle_degrees};

use std::path::PathBuf;

/// Why a report item could not be computed or written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The inputs contradict each other (lengths, indices, non-finite values).
    #[error("invalid reporter input: {0}")]
    BadInput(String),
    /// The geometry does not determine the result (e.g. collinear midpoints for a plane).
    #[error("degenerate input: {0}")]
    Degenerate(String),
    /// A dense eigendecomposition failed to converge.
    #[error("eigendecomposition failed in {0}")]
    Eigen(&'static str),
    /// Writing a file failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file that was being written.
        path: PathBuf,
        /// What the file system said.
        source: std::io::Error,
    },
    /// Drawing a picture failed.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The picture that was being drawn.
        path: PathBuf,
        /// What the drawing backend said.
        message: String,
    },
}
