//! Scoring symmetry maps against ground truth (DESIGN.md §5): d_C (eq. 23), the Princeton
//! error curve, the Kim et al. correspondence rate, on surface geodesics.
//!
//! # Layout
//!
//! * [`maps`]: readers of predicted maps (SHREC'16 `.corr` surface points, plain vertex
//!   maps, 0- or 1-based) and of ground truth (TOSCA `.sym`, SHREC'16 `kidXX_sym.txt`, plain
//!   maps).
//! * [`curve`]: the Princeton curve and the correspondence rate on per-vertex errors.
//! * [`score`]: one map on one mesh: which vertices are scored, geodesic errors by the heat
//!   method, d_C and the rest in a [`score::MeshScore`].
//! * [`results`]: a results folder (`OUT/<mesh-id>/summary.json` with `best.corr` or
//!   `map.txt`) read mesh by mesh.
//! * [`report`]: per-mesh rows, aggregates over meshes and folder prefixes, and the
//!   `eval.csv` / `curves.csv` files, written atomically.
//! * Every failure is an [`EvaluationError`] naming the file and line.

#![warn(missing_docs)]

pub mod curve;
mod error;
pub mod maps;
pub mod report;
pub mod results;
pub mod score;

pub use error::EvaluationError;
