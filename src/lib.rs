//! diffsym: intrinsic symmetries of non-rigid shapes under the diffusion metric, robust to
//! topological noise (Raviv, Bronstein, Bronstein, Kimmel, Sapiro).
//!
//! # Layout
//! - `stages/loader` (`diffsym_loader`): PLY/OBJ/OFF reading, cleaning and its report.
//! - `stages/laplacian` (`diffsym_laplacian`): cotangent stiffness and mixed-Voronoi mass.
//! - `stages/eigensolver` (`diffsym_eigensolver`): shift-invert block Krylov-Schur eigenpairs.
//! - [`cache`]: the Arrow IPC eigenbasis cache that sits in front of the eigensolver.
//! - [`spectrum`]: mesh → operators → eigenbasis through the cache, the unit both the CLI
//!   and the pipeline call.
//! - `src/main.rs`: the `diffsym` command line.

pub mod cache;
pub mod spectrum;
