//! diffsym: intrinsic symmetries of non-rigid shapes under the diffusion metric, robust to
//! topological noise (Raviv, Bronstein, Bronstein, Kimmel, Sapiro).
//!
//! # Layout
//! - `stages/loader` (`diffsym_loader`): PLY/OBJ/OFF reading, cleaning and its report.
//! - `stages/laplacian` (`diffsym_laplacian`): cotangent stiffness and mixed-Voronoi mass.
//! - `stages/eigensolver` (`diffsym_eigensolver`): shift-invert block Krylov-Schur eigenpairs.
//! - `stages/distance`, `sampler`, `matcher`, `search`, `gmds`, `reporter`: the symmetry
//!   stages, from the diffusion embedding to dense maps and their analysis; `evaluation` and
//!   `perturb`: scoring against ground truth and topological noise.
//! - [`inputs`]: finding the meshes of a run (files, folder walks, stdin) and their ids.
//! - [`cache`]: the Arrow IPC eigenbasis cache that sits in front of the eigensolver.
//! - [`spectrum`]: mesh → operators → eigenbasis through the cache, the unit both the CLI
//!   and the pipeline call.
//! - [`runtime`]: the generic streaming runtime: stage workers on bounded channels, error
//!   envelopes, per-stage metrics and tracing. It knows items and stages, never geometry.
//! - [`pipeline`]: the concrete `diffsym run` pipeline on the runtime: load → laplacian →
//!   eigen (through the cache) → distance → sampler → matcher → search → gmds → reporter,
//!   resumable by content key; `run.arrow` and `report.html` per run.
//! - [`outputs`]: a mesh's `maps.arrow`, `best.corr`, coloured PLY files and pictures.
//! - [`watch`]: the `diffsym watch` ingest daemon: notify + rescan intake, stability rule,
//!   fsync'd journal, HTTP `/healthz` `/status` `/metrics`, feeding [`pipeline::run_stream`].
//! - [`evaluate`]: `diffsym eval`, a results folder scored against ground truth (d_C,
//!   Princeton curve, correspondence rate) with `diffsym_evaluation`.
//! - `src/main.rs`: the `diffsym` command line.

pub mod cache;
pub mod evaluate;
pub mod inputs;
pub mod outputs;
pub mod pipeline;
pub mod runtime;
pub mod spectrum;
pub mod watch;
