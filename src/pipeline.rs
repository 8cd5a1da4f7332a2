//! The concrete pipeline of `diffsym run`: discovery → load → laplacian → eigen (through the
//! cache) → distance → sampler → matcher → search → gmds → reporter, on the generic
//! [`runtime`](crate::runtime).
//!
//! Resumable: each mesh's outputs are keyed by the BLAKE3 hash of its file's bytes and the
//! run's parameters; a mesh whose `summary.json` carries the same key is skipped (counted as
//! cached) unless `force` is set. Every output is written atomically, so an interrupted run
//! leaves complete results only; temporary files of a killed run are removed at the next
//! start.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use diffsym_distance::{
    DiffusionEmbedding, DistanceCache, DistanceMatrix, Metric, MetricKind, SurfacePoint,
};
use diffsym_eigensolver::EigenParams;
use diffsym_gmds::{DenseMap, GmdsParams};
use diffsym_laplacian::Operators;
use diffsym_loader::{CleaningReport, FileKind, Mesh, clean, parse_bytes};
use diffsym_matcher::Candidates;
use diffsym_sampler::Sampling;
use diffsym_search::coarse::CoarseParams;
use diffsym_search::space::{SpaceParams, SymmetrySpace};
use diffsym_search::{SearchResult, Surface};
use faer::Par;
use serde::{Deserialize, Serialize};

use crate::cache::{EigenbasisCache, write_arrow_file, write_atomically};
use crate::inputs::{MeshInput, discover};
use crate::runtime::{
    Envelope, Pipeline, Progress, RunMetrics, RunReport, RuntimeConfig, SinkSpec, StageError,
    StageSpec,
};
use crate::spectrum::{CacheOutcome, Spectrum, eigenbasis_through_cache};

/// Version of the per-mesh summary layout; part of the resume key.
pub const SUMMARY_FORMAT: &str = "diffsym-summary-v7";

/// How many of the best non-identity symmetries GMDS refines by default ("the best few").
pub const DEFAULT_REFINE: usize = 2;

/// How many of the best non-identity symmetries GMDS screens by default, to choose the ones it
/// refines ([`diffsym_gmds::screen`]). Measured on the 27 shared meshes (TOSCA / kids median
/// d_C of the chosen map): the search's first alone 0.0215 / 0.0905; the screen's choice of
/// the best 2 0.0215 / 0.0587, of 4 0.0189 / 0.0587, of 8 the same at twice the cost.
pub const DEFAULT_SCREEN: usize = 4;

/// Stage names, in pipeline order (the source row is called `source`).
pub const STAGES: [&str; 9] = [
    "load",
    "laplacian",
    "eigen",
    "distance",
    "sampler",
    "matcher",
    "search",
    "gmds",
    "reporter",
];

/// Worker threads per stage.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageWorkers {
    /// Parsing and cleaning.
    pub load: usize,
    /// Operator assembly.
    pub laplacian: usize,
    /// Eigensolves (the expensive stage).
    pub eigen: usize,
}

impl Default for StageWorkers {
    /// One worker per stage except the eigensolver, which gets one per core.
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self {
            load: 1,
            laplacian: 1,
            eigen: cores,
        }
    }
}

/// Everything a run needs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Files, folders, or `-` for a list on stdin.
    pub inputs: Vec<PathBuf>,
    /// Output folder: `<out>/<mesh-id>/summary.json`, `<out>/run.arrow`.
    pub out: PathBuf,
    /// Eigensolver parameters.
    pub eigen: EigenParams,
    /// Metric, sampling, matching and search parameters of the coarse symmetries.
    pub coarse: CoarseParams,
    /// GMDS parameters of the dense maps.
    pub gmds: GmdsParams,
    /// How many of the best non-identity symmetries GMDS refines into dense maps; 0: the
    /// coarse symmetries only (no dense maps, pictures or symmetry space).
    pub refine: usize,
    /// How many of the best non-identity symmetries GMDS screens (coarse-level GMDS and the
    /// functional residual) to choose the `refine` it refines; at least `refine` are, and twice
    /// as many when none of the refined maps is confirmed ([`diffsym_gmds::choose_dense_maps`]).
    pub screen: usize,
    /// Eigenbasis cache, if any.
    pub cache: Option<EigenbasisCache>,
    /// Recompute meshes whose outputs already exist.
    pub force: bool,
    /// Worker threads per stage.
    pub workers: StageWorkers,
    /// Input-channel capacity of every stage.
    pub queue: usize,
    /// Cap on stage worker threads in total (each eigensolve runs on one thread).
    pub jobs: Option<usize>,
    /// Set to stop taking new meshes; in-flight ones finish.
    pub cancel: Option<Arc<AtomicBool>>,
    /// The symmetry space's ε (or ε sweep) and the ground truth the reporter compares with.
    pub report: ReportOptions,
}

/// What the reporter adds to the symmetries: the sampled symmetry space and, where ground
/// truth exists, the reflection planes measured against it.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOptions {
    /// One symmetry space per entry (sec. 3.3), each a panel of `symmetry-space.png`; several
    /// make the ε sweep of fig. 6. Default: one, at ε = 0.3 (doubled until 150 maps fit).
    pub space: Vec<SpaceParams>,
    /// The shared data folder whose ground truth (found by each mesh's name, as `diffsym
    /// eval` finds it) the reflection planes are compared with; `None`: no comparison.
    pub data: Option<PathBuf>,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self {
            space: vec![SpaceParams::default()],
            data: None,
        }
    }
}

impl ReportOptions {
    /// The ε sweep of fig. 6: one symmetry space at exactly each ε (relative to the
    /// representatives' diameter), in the order given.
    pub fn with_space_epsilons(mut self, epsilons: &[f64]) -> Self {
        self.space = epsilons.iter().map(|&e| SpaceParams::exactly(e)).collect();
        self
    }
}

/// What became of one mesh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeshStatus {
    /// Processed in this run.
    Done,
    /// Outputs from an earlier run with the same key were kept.
    Cached,
    /// A stage failed; `stage` and `reason` say where and why.
    Failed { stage: String, reason: String },
}

/// One mesh's line in the run table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MeshOutcome {
    /// Mesh id (output folder name).
    pub id: String,
    /// Input file.
    pub source: PathBuf,
    /// Done, cached or failed.
    pub status: MeshStatus,
    /// The summary, when there is one.
    pub summary: Option<MeshSummary>,
}

/// The `summary.json` of one mesh (DESIGN §4).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MeshSummary {
    /// [`SUMMARY_FORMAT`].
    pub format: String,
    /// Input path.
    pub mesh: PathBuf,
    /// Mesh id.
    pub id: String,
    /// Resume key: BLAKE3 of the file's bytes, the format and the parameters.
    pub key: String,
    /// Input vertex count.
    pub vertices: usize,
    /// Input face count.
    pub faces: usize,
    /// The cleaning report.
    pub report: CleaningReport,
    /// The parameters of the run that made this summary.
    pub parameters: serde_json::Value,
    /// Eigenvalues, ascending (unit-area mesh).
    pub eigenvalues: Vec<f64>,
    /// How the eigenbasis was obtained and how accurate it is.
    pub eigenbasis: EigenbasisSummary,
    /// Approximate symmetries, the run's ranking: the identity, then the refined ones best
    /// first (the first of them is `best`), then the others in the search's order (by
    /// distortion, eq. 11).
    pub symmetries: Vec<SymmetrySummary>,
    /// Id of the symmetry whose dense map is `best.corr`, the first refined one: a map the
    /// triangulation confirms before the others, each group by its dense map's functional
    /// residual ([`diffsym_gmds::choose_dense_maps`]); none without dense maps.
    #[serde(default)]
    pub best: Option<usize>,
    /// How the search went.
    pub search: SearchSummary,
    /// The mesh's other output files, relative to its folder.
    #[serde(default)]
    pub files: Vec<PathBuf>,
    /// The sampled symmetry space (sec. 3.3), one entry per ε of the run (several: the sweep
    /// of fig. 6), each a panel of `symmetry-space.png`; empty without dense maps.
    #[serde(default)]
    pub symmetry_space: Vec<SpaceSummary>,
    /// The ground-truth file the reflection planes were compared with, if the run's data
    /// folder holds one for this mesh.
    #[serde(default)]
    pub ground_truth: Option<PathBuf>,
    /// Seconds per stage.
    pub timings: BTreeMap<String, f64>,
}

/// One symmetry in `summary.json` (DESIGN §4).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SymmetrySummary {
    /// The search's rank, 0 for the identity (the id in `maps.arrow`).
    pub id: usize,
    /// `identity`, `reflection` (orientation-reversing) or `other`.
    pub kind: String,
    /// The ranking distortion over the representatives, relative to their diameter.
    pub distortion: f64,
    /// L∞ distortion (eq. 6) over the representatives, relative to their diameter.
    pub max_distortion: f64,
    /// Coarse correspondence as input vertex indices: `[vertex, image_vertex]`.
    pub pairs: Vec<[u32; 2]>,
    /// For a refined symmetry, the same representatives' images under its dense map (the
    /// nearest vertex of each image), input indices: where the run finally sends them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dense_pairs: Option<Vec<[u32; 2]>>,
    /// What found it: `search` (the branch-and-bound and its seeds), or `triangulation`
    /// (the triangulation's own reflection, looked for when no candidate's dense map was
    /// confirmed: [`diffsym_gmds::triangulation_dense_map`]; its dense map is not moved by
    /// GMDS).
    #[serde(default = "found_by_search")]
    pub found_by: String,
    /// Whether GMDS refined it into a dense map (in `maps.arrow`).
    pub refined: bool,
    /// For a symmetry GMDS screened: how far its screened map is from a functional isometry
    /// ([`diffsym_search::spectral::functional_residual`]); the refined ones are those with the lowest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub functional_residual: Option<f64>,
    /// What GMDS did, for a refined symmetry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gmds: Option<GmdsSummary>,
    /// The extrinsic reflection plane (fig. 4), for a refined reflection.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plane: Option<PlaneSummary>,
}

/// [`SymmetrySummary::found_by`] of a summary written before the field.
fn found_by_search() -> String {
    "search".into()
}

/// GMDS and the dense map of one refined symmetry in `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GmdsSummary {
    /// Stress (eq. 22) of the coarse map on the samples, relative to the mean squared distance.
    pub stress_before: f64,
    /// The same after GMDS.
    pub stress_after: f64,
    /// Largest residual before, relative to the largest sample distance.
    pub max_residual_before: f64,
    /// The same after GMDS.
    pub max_residual_after: f64,
    /// Sweeps run.
    pub iterations: usize,
    /// Seconds of GMDS on the samples.
    pub seconds: f64,
    /// Seconds extending the map to every vertex.
    pub extension_seconds: f64,
    /// Seconds of the spectral polish of the vertex map (a functional map fitted on the
    /// eigenbasis, ZoomOut-style).
    pub polish_seconds: f64,
    /// Fraction of the vertices whose image was snapped onto a symmetry of the triangulation
    /// itself (0 where the mesh is not triangulated symmetrically).
    #[serde(default)]
    pub snapped: f64,
    /// Seconds of the snap and of placing the vertices it left free again.
    #[serde(default)]
    pub snap_seconds: f64,
    /// Fraction of vertices v with f(f(v)) within one ring of v.
    pub involution: f64,
    /// The dense map's functional residual (every vertex, mass-weighted): `best` is the
    /// refined symmetry with the lowest.
    pub functional_residual: f64,
    /// Global asymmetry: the largest local asymmetry (eq. 8), in the diffusion metric of the
    /// run's smallest t, relative to the representatives' diameter in that metric.
    pub global_asymmetry: f64,
    /// The vertex (input index) where it is reached.
    pub worst_vertex: u32,
    /// The largest L2 form of the local asymmetry (the root mean square over the samples in
    /// place of eq. 8's maximum), same metric and units: the top of the heat map's scale.
    pub rms_asymmetry_peak: f64,
    /// The diffusion time t of the metric the asymmetry is measured in (the run's smallest).
    pub asymmetry_time: f64,
}

/// The symmetry space of a mesh at one ε in `summary.json` (sec. 3.3, fig. 5-6).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SpaceSummary {
    /// The ε asked for, relative to the representatives' diameter.
    pub requested_epsilon: f64,
    /// The ε used: the one asked for, or (by default) its doubling until enough maps fit.
    pub epsilon: f64,
    /// Maps sampled: admissible assignments at that ε, the identity among them.
    pub maps: usize,
    /// The most maps kept (the cheapest); `maps` equal to it: more may be admissible.
    pub max_maps: usize,
    /// Of the maps, the local minima of eq. 11.
    pub local_minima: usize,
    /// Which budget stopped the enumeration early, if any (then more maps are admissible).
    pub budget_hit: Option<String>,
    /// Share of the eq. 9 distances' structure the 2-D MDS picture keeps (none for a space
    /// of one map).
    pub mds_captured: Option<f64>,
}

/// A reflection plane in input units: points p with normal · p = offset.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlaneSummary {
    /// Unit normal.
    pub normal: [f64; 3],
    /// Offset along the normal.
    pub offset: f64,
    /// RMS distance of the dense map's pairs from mirror images under the plane.
    pub rms_mirror_distance: f64,
    /// Degrees between this plane and the one fitted to the same vertices paired by the
    /// ground truth (fig. 4); null when the run has no ground truth for the mesh.
    #[serde(default)]
    pub angle_to_truth_degrees: Option<f64>,
}

/// Search counters in `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SearchSummary {
    /// Metric the search measured with.
    pub metric: String,
    /// Branch-and-bound nodes visited and pruned.
    pub nodes_visited: u64,
    /// Nodes cut by the distortion bound.
    pub nodes_pruned: u64,
    /// Assignments under ε found.
    pub assignments: usize,
    /// The ε used (relative).
    pub epsilon: f64,
    /// Local minima kept.
    pub local_minima: usize,
    /// Which budget stopped the search early, if any.
    pub budget_hit: Option<String>,
    /// Dense and representative sample counts.
    pub dense_samples: usize,
    /// Representatives.
    pub representatives: usize,
}

/// Accuracy and provenance of a mesh's eigenbasis.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EigenbasisSummary {
    /// Largest per-pair residual.
    pub worst_residual: f64,
    /// ‖ΦᵀAΦ − I‖_max.
    pub orthonormality_error: f64,
    /// Whether the cache served it.
    pub cache: CacheOutcome,
    /// Solver counters (zeros on a cache hit).
    pub solver: diffsym_eigensolver::SolveStats,
}

/// What a finished run hands back.
#[derive(Debug)]
pub struct RunResult {
    /// Per-stage metrics of the processed meshes.
    pub report: RunReport,
    /// Every mesh, in order of completion (cached ones first).
    pub meshes: Vec<MeshOutcome>,
}

impl RunResult {
    /// The failed meshes.
    pub fn failures(&self) -> impl Iterator<Item = &MeshOutcome> {
        self.meshes
            .iter()
            .filter(|m| matches!(m.status, MeshStatus::Failed { .. }))
    }
}

/// A mesh file read by the source, with its resume key.
struct MeshFile {
    path: PathBuf,
    bytes: Result<Vec<u8>, String>,
    key: String,
}

/// A loaded mesh on its way through the stages.
struct LoadedMesh {
    mesh: Mesh,
    key: String,
}

struct MeshWithOperators {
    mesh: Mesh,
    key: String,
    operators: Operators,
}

struct SolvedMesh {
    mesh: Mesh,
    key: String,
    spectrum: Spectrum,
}

struct MeasuredMesh {
    solved: SolvedMesh,
    cache: DistanceCache,
}

struct SampledMesh {
    measured: MeasuredMesh,
    sampling: Sampling,
}

struct MatchedMesh {
    solved: SolvedMesh,
    /// The distance stage's metric, for GMDS.
    metric: Metric,
    sampling: Sampling,
    distances: DistanceMatrix,
    candidates: Candidates,
}

struct SymmetricMesh {
    solved: SolvedMesh,
    /// As in [`MatchedMesh`], until the gmds stage takes it.
    metric: Option<Metric>,
    /// The dense samples' distances, until the gmds stage takes them (its targets under
    /// geodesics).
    distances: Option<DistanceMatrix>,
    sampling: Sampling,
    result: SearchResult,
    /// The sampled symmetry space of each of [`ReportOptions::space`] (with its parameters),
    /// when dense maps are made (`refine` > 0).
    spaces: Vec<(SpaceParams, SymmetrySpace)>,
}

struct RefinedMesh {
    symmetric: SymmetricMesh,
    embedding: DiffusionEmbedding,
    /// (symmetry id, its dense map), best (lowest functional residual) first.
    maps: Vec<(usize, DenseMap)>,
    /// (symmetry id, its functional residual) of every screened symmetry.
    residuals: Vec<(usize, f64)>,
    /// The id of the triangulation's own reflection, when the gmds stage added it.
    triangulation: Option<usize>,
}

/// The parameters that change a mesh's results, as recorded in its summary and hashed into
/// its key.
pub fn parameters_json(options: &RunOptions) -> serde_json::Value {
    // Debug form of the coarse parameters: they change results, so they enter the key.
    serde_json::json!({
        "eigen": options.eigen,
        "coarse": format!("{:?}", options.coarse),
        "gmds": format!("{:?}", options.gmds),
        "refine": options.refine,
        "screen": options.screen,
        "space": format!("{:?}", options.report.space),
        "data": options.report.data,
    })
}

/// BLAKE3 of the file's bytes, the summary format and the parameters: the key a mesh's
/// `summary.json` carries.
pub fn resume_key(bytes: &[u8], parameters: &serde_json::Value) -> String {
    let mut hasher = blake3::Hasher::new();
    hasher.update(SUMMARY_FORMAT.as_bytes());
    hasher.update(parameters.to_string().as_bytes());
    hasher.update(bytes);
    hasher.finalize().to_hex().to_string()
}

fn summary_path(out: &Path, id: &str) -> PathBuf {
    out.join(id).join("summary.json")
}

/// The summary of an earlier run, if it exists and parses.
fn existing_summary(out: &Path, id: &str) -> Option<MeshSummary> {
    let bytes = std::fs::read(summary_path(out, id)).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// Removes temporary files (`.<name>.<pid>-<n>.tmp`) that a killed run left in `out`.
fn remove_stale_temporaries(out: &Path) {
    let Ok(entries) = std::fs::read_dir(out) else {
        return;
    };
    for dir in entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .chain([out.to_owned()])
    {
        let Ok(files) = std::fs::read_dir(&dir) else {
            continue;
        };
        for file in files.flatten() {
            let name = file.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.ends_with(".tmp") {
                match std::fs::remove_file(file.path()) {
                    Ok(()) => {
                        tracing::info!(file = %file.path().display(), "removed a partial file of an interrupted run")
                    }
                    Err(e) => {
                        tracing::warn!(file = %file.path().display(), error = %e, "could not remove a partial file")
                    }
                }
            }
        }
    }
}

/// Runs the pipeline over every mesh of `options.inputs`. `on_mesh` is called on the
/// reporter thread as each mesh finishes (cached ones as they are found); `on_start` gets the
/// live progress of the run, for a progress bar.
pub fn run(
    options: &RunOptions,
    mut on_mesh: impl FnMut(&MeshOutcome),
    on_start: impl FnOnce(Box<dyn Fn() -> Progress + Send + Sync>),
) -> std::io::Result<RunResult> {
    let cached: Mutex<Vec<MeshOutcome>> = Mutex::new(Vec::new());
    let discovery_failures: Mutex<Vec<MeshOutcome>> = Mutex::new(Vec::new());
    let inputs = discover(options.inputs.clone()).filter_map(|found| match found {
        Ok(input) => Some(input),
        Err(e) => {
            tracing::warn!(error = %e, "input skipped");
            discovery_failures
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(MeshOutcome {
                    id: String::new(),
                    source: PathBuf::new(),
                    status: MeshStatus::Failed {
                        stage: "source".into(),
                        reason: e.to_string(),
                    },
                    summary: None,
                });
            None
        }
    });
    let mut finished = Vec::new();
    let report = run_stream(
        options,
        inputs,
        |outcome| {
            cached
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(outcome)
        },
        |outcome| {
            on_mesh(&outcome);
            finished.push(outcome);
        },
        |metrics| on_start(Box::new(move || metrics.progress())),
    )?;
    let mut meshes = discovery_failures
        .into_inner()
        .unwrap_or_else(|p| p.into_inner());
    meshes.extend(cached.into_inner().unwrap_or_else(|p| p.into_inner()));
    meshes.extend(finished);
    Ok(RunResult { report, meshes })
}

/// Runs the pipeline over a stream of meshes until it ends (or `options.cancel` is set),
/// keeping nothing per mesh: the entry point of a long-lived ingest (`diffsym watch`), where
/// `inputs` is typically a channel receiver that blocks until the next mesh arrives.
/// `options.inputs` is ignored.
///
/// `on_cached` is called on the source thread for each mesh whose outputs already exist
/// with the same key (it never enters the stages); `on_mesh` on the calling thread (the
/// reporter) as each processed mesh finishes, done or failed; `on_start` gets the live
/// metrics once the stages run. Returns the per-stage report of the processed meshes.
pub fn run_stream(
    options: &RunOptions,
    inputs: impl Iterator<Item = MeshInput> + Send,
    mut on_cached: impl FnMut(MeshOutcome) + Send,
    mut on_mesh: impl FnMut(MeshOutcome),
    on_start: impl FnOnce(Arc<RunMetrics>),
) -> std::io::Result<RunReport> {
    std::fs::create_dir_all(&options.out)?;
    remove_stale_temporaries(&options.out);
    let parameters = parameters_json(options);
    // One thread per eigensolve: the pipeline's parallelism is several meshes at once (one
    // eigen worker per core by default). faer's threaded kernels gained under 10 % on a quiet
    // machine and lost up to 7x when the cores were shared with other work.
    let eigen_par = Par::Seq;

    let source = inputs.filter_map(|input| {
        let MeshInput { id, path } = input;
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()));
        let key = bytes
            .as_ref()
            .map_or_else(|_| String::new(), |b| resume_key(b, &parameters));
        let earlier = (!options.force && bytes.is_ok())
            .then(|| existing_summary(&options.out, &id))
            .flatten()
            .filter(|s| s.key == key);
        if let Some(summary) = earlier {
            on_cached(MeshOutcome {
                id,
                source: path,
                status: MeshStatus::Cached,
                summary: Some(summary),
            });
            return None;
        }
        Some(
            Envelope::new(id, path.clone(), MeshFile { path, bytes, key })
                .with_params(parameters.clone()),
        )
    });

    let config = RuntimeConfig {
        cancel: options.cancel.clone(),
        jobs: options.jobs,
        expected_items: None,
    };
    let stage = |name: &str, workers: usize| {
        StageSpec::new(name)
            .workers(workers)
            .capacity(options.queue)
    };
    let pipeline = Pipeline::new(config).source(source).stage(
        stage("load", options.workers.load),
        |file: MeshFile| {
            let bytes = file.bytes.map_err(StageError::msg)?;
            let raw = parse_bytes(FileKind::from_path(&file.path)?, &bytes, &file.path)?;
            Ok::<_, StageError>(LoadedMesh {
                mesh: clean(raw)?,
                key: file.key,
            })
        },
    );
    let run = pipeline
        .stage(
            stage("laplacian", options.workers.laplacian),
            |loaded: LoadedMesh| {
                let operators =
                    diffsym_laplacian::assemble(&loaded.mesh.positions, &loaded.mesh.triangles)?;
                Ok::<_, StageError>(MeshWithOperators {
                    mesh: loaded.mesh,
                    key: loaded.key,
                    operators,
                })
            },
        )
        .stage(
            stage("eigen", options.workers.eigen),
            |m: MeshWithOperators| {
                let spectrum = eigenbasis_through_cache(
                    &m.mesh,
                    m.operators,
                    &options.eigen,
                    options.cache.as_ref(),
                    eigen_par,
                )?;
                Ok::<_, StageError>(SolvedMesh {
                    mesh: m.mesh,
                    key: m.key,
                    spectrum,
                })
            },
        )
        .stage(stage("distance", 1), |s: SolvedMesh| {
            let cache = diffsym_search::coarse::distance_cache(
                &s.mesh.positions,
                &s.mesh.triangles,
                &s.spectrum.operators,
                &s.spectrum.basis,
                &options.coarse,
                Par::Seq,
            )?;
            Ok::<_, StageError>(MeasuredMesh { solved: s, cache })
        })
        .stage(stage("sampler", 1), |mut m: MeasuredMesh| {
            let sampling = diffsym_sampler::farthest_point_sampling(
                &mut m.cache,
                &m.solved.spectrum.operators.mass,
                &options.coarse.sampling,
            )?;
            Ok::<_, StageError>(SampledMesh {
                measured: m,
                sampling,
            })
        })
        .stage(stage("matcher", 1), |s: SampledMesh| {
            let SampledMesh {
                measured: MeasuredMesh { solved, mut cache },
                sampling,
            } = s;
            let distances = cache.matrix(&sampling.points);
            let candidates =
                diffsym_matcher::candidates(&distances, &sampling, &options.coarse.matcher);
            Ok::<_, StageError>(MatchedMesh {
                solved,
                metric: cache.into_metric(),
                sampling,
                distances,
                candidates,
            })
        })
        .stage(stage("search", 1), |m: MatchedMesh| {
            let surface = Surface {
                positions: &m.solved.mesh.positions,
                triangles: &m.solved.mesh.triangles,
            };
            let seeds = diffsym_search::coarse::sign_flip_seeds(
                &m.solved.spectrum.basis,
                &m.sampling,
                &m.distances,
                &options.coarse,
            )
            .map_err(|e| StageError::msg(e.to_string()))?;
            let result = diffsym_search::search(
                &m.distances,
                &m.sampling,
                &m.candidates,
                &seeds,
                surface,
                &options.coarse.search,
            );
            // The symmetry space is drawn beside the dense maps: none without them.
            let sweep = if options.refine > 0 {
                options.report.space.as_slice()
            } else {
                &[]
            };
            let spaces = sweep
                .iter()
                .map(|space| {
                    let sampled = diffsym_search::space::symmetry_space(
                        &m.distances,
                        &m.sampling,
                        &m.candidates,
                        &options.coarse.search,
                        space,
                    );
                    (space.clone(), sampled)
                })
                .collect();
            Ok::<_, StageError>(SymmetricMesh {
                solved: m.solved,
                metric: Some(m.metric),
                distances: Some(m.distances),
                sampling: m.sampling,
                result,
                spaces,
            })
        })
        .stage(stage("gmds", 1), |mut m: SymmetricMesh| {
            // The screen, the extension to every vertex and the reporter measure with the
            // diffusion embedding: the distance stage's, or, under geodesics, one made here,
            // where GMDS on the samples measures with the geodesics themselves.
            let diffusion =
                || DiffusionEmbedding::new(&m.solved.spectrum.basis, &options.coarse.diffusion);
            let (embedding, heat) = match m.metric.take() {
                Some(Metric::Diffusion(embedding)) => (embedding, None),
                Some(Metric::Geodesic(heat)) => (diffusion()?, Some(heat)),
                None => (diffusion()?, None),
            };
            let targets = m.distances.take();
            let geodesic = heat
                .as_deref()
                .zip(targets.as_ref())
                .map(|(heat, targets)| diffsym_gmds::GeodesicSamples { heat, targets });
            let mesh = &m.solved.mesh;
            let surface = diffsym_gmds::Surface::new(mesh.positions.len(), &mesh.triangles);
            let sources = &m.sampling.points;
            // Screen the best few candidates; refine the ones nearest a functional isometry,
            // best first, from their coarse maps (the refinement repeats the screen's coarse
            // level exactly, so its stress and d_C "before" are the coarse map's).
            let candidates = m
                .result
                .symmetries
                .iter()
                .skip(1)
                .map(|symmetry| {
                    let initial = symmetry
                        .dense_map
                        .iter()
                        .map(|&q| {
                            surface.vertex_point(sources[q as usize]).ok_or_else(|| {
                                StageError::msg(format!("sample {q} is on no triangle"))
                            })
                        })
                        .collect::<Result<Vec<SurfacePoint>, _>>()?;
                    Ok((symmetry.id, initial))
                })
                .collect::<Result<Vec<_>, StageError>>()?;
            let data = diffsym_gmds::MeshData {
                embedding: &embedding,
                geodesic,
                eigenvectors: m.solved.spectrum.basis.vectors.as_ref(),
                mass: &m.solved.spectrum.operators.mass,
                positions: &mesh.positions,
                surface: &surface,
                sources,
                cell_area: &m.sampling.cell_area,
            };
            let selection = diffsym_gmds::Selection {
                refine: options.refine,
                screen: options.screen,
            };
            let chosen = diffsym_gmds::choose_dense_maps(
                data,
                &candidates,
                selection,
                &options.gmds,
                Par::Seq,
            )?;
            // The triangulation's own reflection, when it was made a dense map, is listed
            // beside the search's symmetries, measured as they are.
            if let Some(distances) = &targets
                && let Some(symmetry) = chosen.triangulation_symmetry(
                    distances,
                    &m.sampling,
                    Surface {
                        positions: &mesh.positions,
                        triangles: &mesh.triangles,
                    },
                    &options.coarse.search,
                )
            {
                m.result.symmetries.push(symmetry);
            }
            let triangulation = chosen.triangulation;
            let (maps, residuals) = (chosen.maps, chosen.residuals);
            Ok::<_, StageError>(RefinedMesh {
                symmetric: m,
                embedding,
                maps,
                residuals,
                triangulation,
            })
        })
        .sink(
            SinkSpec::new("reporter").capacity(options.queue),
            |envelope: Envelope<RefinedMesh>| {
                on_mesh(report(
                    &options.out,
                    &parameters,
                    options.coarse.metric,
                    options.report.data.as_deref(),
                    envelope,
                ));
            },
        );
    on_start(run.metrics());
    Ok(run.wait())
}

/// The reporter: writes `summary.json` and the mesh's other files (`maps.arrow`,
/// `best.corr`, pictures) for a healthy mesh, describes a failed one. `data` is the folder
/// holding the ground truth, if the run has one.
fn report(
    out: &Path,
    parameters: &serde_json::Value,
    metric: MetricKind,
    data: Option<&Path>,
    envelope: Envelope<RefinedMesh>,
) -> MeshOutcome {
    let start = Instant::now();
    let mut timings: BTreeMap<String, f64> = envelope.timings.iter().cloned().collect();
    let solved = match envelope.payload {
        Ok(solved) => solved,
        Err(failure) => {
            return MeshOutcome {
                id: envelope.name,
                source: envelope.path,
                status: MeshStatus::Failed {
                    stage: failure.stage,
                    reason: failure.message,
                },
                summary: None,
            };
        }
    };
    let RefinedMesh {
        symmetric:
            SymmetricMesh {
                solved:
                    SolvedMesh {
                        mesh,
                        key,
                        spectrum,
                    },
                sampling,
                result,
                spaces,
                ..
            },
        embedding,
        maps,
        residuals,
        triangulation,
    } = solved;
    let dir = out.join(&envelope.name);
    let truth = data
        .filter(|_| !maps.is_empty())
        .and_then(|data| ground_truth(&envelope.path, &mesh, data));
    let analysis = match analyse(
        &dir,
        &mesh,
        &embedding,
        &sampling,
        &result,
        &spaces,
        &maps,
        truth.as_ref().map(|(_, partner)| partner.as_slice()),
    ) {
        Ok(analysis) => analysis,
        Err(reason) => {
            return MeshOutcome {
                id: envelope.name,
                source: envelope.path,
                status: MeshStatus::Failed {
                    stage: "reporter".into(),
                    reason,
                },
                summary: None,
            };
        }
    };
    let to_input = |v: u32| mesh.vertex_to_input.get(v as usize).copied().unwrap_or(v);
    let symmetries = final_order(&result.symmetries, &maps)
        .into_iter()
        .map(|s| {
            let refined = analysis.refined.iter().find(|r| r.id == s.id);
            let dense = maps.iter().find(|(id, _)| *id == s.id).map(|(_, map)| map);
            SymmetrySummary {
                id: s.id,
                kind: s.kind.as_str().to_string(),
                distortion: s.distortion,
                max_distortion: s.max_distortion,
                pairs: s
                    .pairs
                    .iter()
                    .map(|&(a, b)| [to_input(a), to_input(b)])
                    .collect(),
                dense_pairs: dense.map(|map| {
                    s.pairs
                        .iter()
                        .map(|&(v, _)| [to_input(v), to_input(map.image_vertex[v as usize])])
                        .collect()
                }),
                found_by: if Some(s.id) == triangulation {
                    "triangulation"
                } else {
                    "search"
                }
                .into(),
                refined: refined.is_some(),
                functional_residual: residuals
                    .iter()
                    .find(|(id, _)| *id == s.id)
                    .map(|&(_, r)| r),
                gmds: refined.map(|r| r.gmds.clone()),
                plane: refined.and_then(|r| r.plane.clone()),
            }
        })
        .collect();
    let stats = &result.stats;
    let search = SearchSummary {
        metric: metric.to_string(),
        nodes_visited: stats.nodes_visited,
        nodes_pruned: stats.nodes_pruned,
        assignments: stats.assignments,
        epsilon: stats.epsilon,
        local_minima: stats.local_minima,
        budget_hit: stats.budget_hit.map(|b| format!("{b:?}")),
        dense_samples: sampling.points.len(),
        representatives: sampling.sparse,
    };
    let basis = &spectrum.basis;
    let mut summary = MeshSummary {
        format: SUMMARY_FORMAT.into(),
        mesh: envelope.path.clone(),
        id: envelope.name.clone(),
        key,
        vertices: mesh.report.input_vertices,
        faces: mesh.report.input_faces,
        report: mesh.report.clone(),
        parameters: parameters.clone(),
        eigenvalues: basis.values.clone(),
        symmetries,
        best: maps.first().map(|(id, _)| *id),
        search,
        files: analysis.files,
        symmetry_space: analysis.symmetry_space,
        ground_truth: truth.map(|(path, _)| path),
        eigenbasis: EigenbasisSummary {
            worst_residual: basis.residuals.iter().cloned().fold(0.0, f64::max),
            orthonormality_error: basis.orthonormality_error,
            cache: spectrum.cache.clone(),
            solver: basis.stats.clone(),
        },
        timings: BTreeMap::new(),
    };
    timings.insert("reporter".into(), start.elapsed().as_secs_f64());
    summary.timings = timings;
    let path = summary_path(out, &envelope.name);
    let written = Ok(()).and_then(|()| {
        write_atomically(&path, |f| {
            serde_json::to_writer_pretty(std::io::BufWriter::new(f), &summary)
                .map_err(std::io::Error::other)
        })
    });
    match written {
        Ok(()) => MeshOutcome {
            id: envelope.name,
            source: envelope.path,
            status: MeshStatus::Done,
            summary: Some(summary),
        },
        Err(e) => MeshOutcome {
            id: envelope.name,
            source: envelope.path,
            status: MeshStatus::Failed {
                stage: "reporter".into(),
                reason: format!("{}: {e}", path.display()),
            },
            summary: None,
        },
    }
}

/// The symmetries in the order `summary.json` lists them, which is the run's verdict: the
/// identity, then the refined ones in the order of their dense maps (`maps`, best first:
/// [`diffsym_gmds::choose_dense_maps`]), then the others in the search's order. Why: the
/// dense maps are measured on the whole surface, the search's ranking on ten
/// representatives, and they disagree where a glued contact moves the representatives
/// (SHREC'16 kids 01, 04, 05, 08, 09: the search ranks the reflection 2nd to 4th, the dense
/// maps first).
fn final_order<'a>(
    symmetries: &'a [diffsym_search::Symmetry],
    maps: &[(usize, DenseMap)],
) -> Vec<&'a diffsym_search::Symmetry> {
    let rank = |s: &diffsym_search::Symmetry| {
        if s.kind == diffsym_search::SymmetryKind::Identity {
            (0, 0)
        } else if let Some(at) = maps.iter().position(|(id, _)| *id == s.id) {
            (1, at)
        } else {
            (2, s.id)
        }
    };
    let mut ordered: Vec<&diffsym_search::Symmetry> = symmetries.iter().collect();
    ordered.sort_by_key(|s| rank(s));
    ordered
}

/// What the reporter worked out for one refined symmetry.
struct RefinedAnalysis {
    id: usize,
    gmds: GmdsSummary,
    plane: Option<PlaneSummary>,
}

/// The reporter's per-mesh analysis and files.
struct Analysis {
    refined: Vec<RefinedAnalysis>,
    files: Vec<PathBuf>,
    symmetry_space: Vec<SpaceSummary>,
}

/// The symmetry ground truth of the mesh read from `source`, looked up under `data` by the
/// mesh's name as `diffsym eval` looks it up: the file and, per cleaned vertex, its true
/// partner. `None` (with a warning when a file exists but does not fit) otherwise.
fn ground_truth(source: &Path, mesh: &Mesh, data: &Path) -> Option<(PathBuf, Vec<Option<u32>>)> {
    match crate::evaluate::find_ground_truth(source, mesh.report.input_vertices, data) {
        Ok(Some(found)) => {
            let truth = diffsym_loader::ground_truth::SymmetryGroundTruth {
                partner: found.partner,
            };
            Some((found.path, truth.on_cleaned(mesh)))
        }
        Ok(None) => None,
        Err(e) => {
            tracing::warn!(mesh = %source.display(), error = %e, "ground truth not used");
            None
        }
    }
}

/// Local asymmetry (eq. 8) and, for reflections, the plane of every refined map (with its
/// angle to the plane of the true pairs when `truth` gives each cleaned vertex's partner);
/// writes `maps.arrow`, `best.corr` (the best refined non-identity map), the pictures and
/// `symmetry-space.png` (a panel per sampled space) into `dir`.
#[allow(clippy::too_many_arguments)]
fn analyse(
    dir: &Path,
    mesh: &Mesh,
    embedding: &DiffusionEmbedding,
    sampling: &Sampling,
    result: &SearchResult,
    spaces: &[(SpaceParams, SymmetrySpace)],
    maps: &[(usize, DenseMap)],
    truth: Option<&[Option<u32>]>,
) -> Result<Analysis, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    // Local asymmetry in the finest scale's metric: coarser times average a local defect away
    // over the body (measured on a stretched hand: README, "Pictures").
    let local = embedding.finest_scale();
    let asymmetry_time = local.scales()[0].t;
    let normaliser = diffsym_reporter::sample_diameter(&local, sampling.representatives());
    let mut refined = Vec::new();
    let mut asymmetries = Vec::new();
    for (id, map) in maps {
        let asymmetry = diffsym_reporter::local_asymmetry(
            &local,
            diffsym_reporter::MapImages {
                triangles: &mesh.triangles,
                samples: &sampling.points,
                sample_images: &map.samples.images,
                vertex_images: &map.vertices,
            },
            normaliser,
            Par::Seq,
        )
        .map_err(|e| e.to_string())?;
        let kind = result
            .symmetries
            .iter()
            .find(|s| s.id == *id)
            .map(|s| s.kind);
        let pairs: Vec<(u32, u32)> = map
            .image_vertex
            .iter()
            .enumerate()
            .map(|(v, &w)| (v as u32, w))
            .collect();
        let plane = (kind == Some(diffsym_search::SymmetryKind::Reflection))
            .then(|| diffsym_reporter::fit_reflection_plane(&mesh.positions, &pairs))
            .transpose()
            .map_err(|e| e.to_string())?
            .map(|p| PlaneSummary {
                normal: p.normal,
                offset: p.offset,
                rms_mirror_distance: p.rms_mirror_distance,
                angle_to_truth_degrees: truth.and_then(|truth| {
                    diffsym_reporter::angle_to_true_plane(&mesh.positions, &pairs, truth)
                        .inspect_err(|e| {
                            tracing::warn!(symmetry = *id, error = %e, "no plane angle to the ground truth")
                        })
                        .ok()
                }),
            });
        refined.push(RefinedAnalysis {
            id: *id,
            gmds: GmdsSummary {
                stress_before: map.samples.stress_before,
                stress_after: map.samples.stress_after,
                max_residual_before: map.samples.max_before,
                max_residual_after: map.samples.max_after,
                iterations: map.samples.iterations,
                seconds: map.samples.seconds,
                extension_seconds: map.extension_seconds,
                polish_seconds: map.polish_seconds,
                snapped: map.snapped,
                snap_seconds: map.snap_seconds,
                involution: map.involution,
                functional_residual: map.functional_residual,
                global_asymmetry: asymmetry.global,
                worst_vertex: mesh.vertex_to_input[asymmetry.worst_vertex as usize],
                rms_asymmetry_peak: asymmetry.per_vertex_rms.iter().copied().fold(0.0, f64::max),
                asymmetry_time,
            },
            plane,
        });
        asymmetries.push(asymmetry);
    }
    let symmetries: Vec<crate::outputs::RefinedSymmetry<'_>> = maps
        .iter()
        .zip(&asymmetries)
        .map(|((id, map), asymmetry)| {
            let symmetry = result.symmetries.iter().find(|s| s.id == *id);
            crate::outputs::RefinedSymmetry {
                id: *id,
                kind: symmetry.map_or("other", |s| s.kind.as_str()),
                distortion: symmetry.map_or(f64::NAN, |s| s.distortion),
                map,
                asymmetry: &asymmetry.per_vertex,
                asymmetry_rms: &asymmetry.per_vertex_rms,
            }
        })
        .collect();
    let mut files = Vec::new();
    let io = |path: &Path, e: std::io::Error| format!("{}: {e}", path.display());
    if !symmetries.is_empty() {
        let path = dir.join("maps.arrow");
        crate::outputs::write_maps_arrow(&path, mesh, &symmetries).map_err(|e| io(&path, e))?;
        files.push(PathBuf::from("maps.arrow"));
        let path = dir.join("best.corr");
        crate::outputs::write_corr(&path, mesh, symmetries[0].map).map_err(|e| io(&path, e))?;
        files.push(PathBuf::from("best.corr"));
    }
    for symmetry in &symmetries {
        files.extend(
            crate::outputs::write_pictures(
                dir,
                mesh,
                embedding,
                &sampling.points,
                symmetry,
                asymmetry_time,
            )
            .map_err(|e| e.to_string())?,
        );
    }
    let mut symmetry_space = Vec::new();
    let mut panels = Vec::new();
    for (params, space) in spaces {
        // Classical MDS needs two maps; a space of the identity alone is one dot.
        let (points, captured) = if space.maps.len() >= 2 {
            let mds = diffsym_reporter::classical_mds(space.matrix().as_ref())
                .map_err(|e| e.to_string())?;
            (mds.coordinates, Some(mds.captured))
        } else {
            (vec![[0.0, 0.0]; space.maps.len()], None)
        };
        let distortions: Vec<f64> = space.maps.iter().map(|m| m.max_distortion).collect();
        let count = space.maps.len();
        let doubled = if space.epsilon == params.epsilon {
            String::new()
        } else {
            format!(" (from {})", params.epsilon)
        };
        let cap = if count >= params.max_maps {
            " (cap)"
        } else {
            ""
        };
        let title = format!("ε = {}{doubled}, {count} maps{cap}", space.epsilon);
        panels.push((title, points, distortions));
        symmetry_space.push(SpaceSummary {
            requested_epsilon: params.epsilon,
            epsilon: space.epsilon,
            maps: count,
            max_maps: params.max_maps,
            local_minima: space.maps.iter().filter(|m| m.local_minimum).count(),
            budget_hit: space.stats.budget_hit.map(|b| format!("{b:?}")),
            mds_captured: captured,
        });
    }
    if !panels.is_empty() {
        let name = PathBuf::from("symmetry-space.png");
        let panels: Vec<diffsym_reporter::plots::SymmetrySpacePanel<'_>> = panels
            .iter()
            .map(
                |(title, points, distortions)| diffsym_reporter::plots::SymmetrySpacePanel {
                    title,
                    points,
                    distortions,
                },
            )
            .collect();
        diffsym_reporter::plots::write_symmetry_space_png(&dir.join(&name), &panels, SPACE_PANEL)
            .map_err(|e| e.to_string())?;
        files.push(name);
    }
    Ok(Analysis {
        refined,
        files,
        symmetry_space,
    })
}

/// Side in pixels of the symmetry-space picture.
const SPACE_PANEL: u32 = 480;

/// Writes `<out>/report.html` (one static page: every mesh with its symmetries, distortions,
/// timings, pictures and files, and the per-stage metrics) from a finished run.
pub fn write_run_report(
    out: &Path,
    meshes: &[MeshOutcome],
    metrics: &RunReport,
) -> Result<PathBuf, diffsym_reporter::ReportError> {
    use diffsym_reporter::html::{Link, MeshReport, MetricsTable, RunReport, SymmetryRow};
    let href = |id: &str, file: &Path| format!("{id}/{}", file.display());
    let meshes: Vec<MeshReport> = meshes
        .iter()
        .map(|m| {
            let failure = match &m.status {
                MeshStatus::Failed { stage, reason } => Some(format!("{stage}: {reason}")),
                _ => None,
            };
            let Some(summary) = &m.summary else {
                return MeshReport {
                    id: m.id.clone(),
                    failure,
                    ..Default::default()
                };
            };
            let picture = |id: usize| {
                let name = PathBuf::from(format!("symmetry-{id}.png"));
                summary.files.contains(&name).then(|| href(&m.id, &name))
            };
            let symmetries = summary
                .symmetries
                .iter()
                .map(|s| SymmetryRow {
                    id: s.id,
                    kind: s.kind.clone(),
                    distortion: s.distortion,
                    global_asymmetry: s.gmds.as_ref().map(|g| g.global_asymmetry),
                    plane: s.plane.as_ref().map(|p| diffsym_reporter::ReflectionPlane {
                        normal: p.normal,
                        offset: p.offset,
                        rms_mirror_distance: p.rms_mirror_distance,
                        pairs: summary.report.vertices,
                    }),
                    plane_error_degrees: s.plane.as_ref().and_then(|p| p.angle_to_truth_degrees),
                    picture: picture(s.id),
                })
                .collect();
            let mut files = vec![Link {
                label: "summary.json".into(),
                href: format!("{}/summary.json", m.id),
            }];
            files.extend(summary.files.iter().map(|f| Link {
                label: f.display().to_string(),
                href: href(&m.id, f),
            }));
            let space = PathBuf::from("symmetry-space.png");
            let space_picture = summary.files.contains(&space).then(|| Link {
                label: format!("{}: {}", m.id, space_caption(&summary.symmetry_space)),
                href: href(&m.id, &space),
            });
            MeshReport {
                id: m.id.clone(),
                vertices: summary.vertices,
                faces: summary.faces,
                symmetries,
                timings: STAGES
                    .iter()
                    .filter_map(|&stage| {
                        summary.timings.get(stage).map(|&t| (stage.to_string(), t))
                    })
                    .collect(),
                thumbnail: summary
                    .symmetries
                    .iter()
                    .find(|s| Some(s.id) == summary.best)
                    .and_then(|s| picture(s.id)),
                files,
                space_picture,
                failure,
            }
        })
        .collect();
    let rows = metrics.table_rows();
    let (columns, rows) = rows
        .split_first()
        .map_or((Vec::new(), Vec::new()), |(h, r)| (h.clone(), r.to_vec()));
    let done = meshes.iter().filter(|m| m.failure.is_none()).count();
    let report = RunReport {
        title: "diffsym run".into(),
        summary: format!(
            "{} meshes, {done} with results, {} failed; {:.1} s, {:.2} meshes/s",
            meshes.len(),
            meshes.len() - done,
            metrics.wall_s,
            metrics.items_per_s
        ),
        meshes,
        stage_metrics: MetricsTable { columns, rows },
        run_files: vec![Link {
            label: "run.arrow".into(),
            href: "run.arrow".into(),
        }],
    };
    diffsym_reporter::html::write_report_html(out, &report)
}

/// The caption of a mesh's symmetry-space picture: per panel, its ε and map count.
fn space_caption(spaces: &[SpaceSummary]) -> String {
    let panels: Vec<String> = spaces
        .iter()
        .map(|s| {
            let budget = s
                .budget_hit
                .as_ref()
                .map_or(String::new(), |b| format!(" ({b} budget hit)"));
            let cap = if s.maps >= s.max_maps { " (cap)" } else { "" };
            format!("ε {}: {} maps{cap}{budget}", s.epsilon, s.maps)
        })
        .collect();
    format!(
        "symmetry space (sec. 3.3, MDS of eq. 9, colour: distortion): {}",
        panels.join("; ")
    )
}

/// Writes the run table `<out>/run.arrow` (Arrow IPC, one row per mesh) atomically.
///
/// Columns: `id`, `source`, `status` (`done` / `cached` / `failed`), `failed_stage`,
/// `reason`, `vertices`, `faces` (input counts), `kept_vertices`, `kept_triangles`,
/// `eigenpairs`, `lambda_1`, `worst_residual`, `eigen_cache`, and `<stage>_s` for each of
/// [`STAGES`]; absent values are null.
pub fn write_run_table(out: &Path, meshes: &[MeshOutcome]) -> std::io::Result<PathBuf> {
    use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
    use arrow_schema::{DataType, Field, Schema};

    let text = |f: &dyn Fn(&MeshOutcome) -> Option<String>| -> ArrayRef {
        Arc::new(StringArray::from(meshes.iter().map(f).collect::<Vec<_>>()))
    };
    let count = |f: &dyn Fn(&MeshSummary) -> u64| -> ArrayRef {
        Arc::new(UInt64Array::from(
            meshes
                .iter()
                .map(|m| m.summary.as_ref().map(f))
                .collect::<Vec<_>>(),
        ))
    };
    let real = |f: &dyn Fn(&MeshSummary) -> Option<f64>| -> ArrayRef {
        Arc::new(Float64Array::from(
            meshes
                .iter()
                .map(|m| m.summary.as_ref().and_then(f))
                .collect::<Vec<_>>(),
        ))
    };
    let failed = |m: &MeshOutcome| match &m.status {
        MeshStatus::Failed { stage, reason } => Some((stage.clone(), reason.clone())),
        _ => None,
    };
    let mut fields = vec![
        Field::new("id", DataType::Utf8, false),
        Field::new("source", DataType::Utf8, false),
        Field::new("status", DataType::Utf8, false),
        Field::new("failed_stage", DataType::Utf8, true),
        Field::new("reason", DataType::Utf8, true),
        Field::new("vertices", DataType::UInt64, true),
        Field::new("faces", DataType::UInt64, true),
        Field::new("kept_vertices", DataType::UInt64, true),
        Field::new("kept_triangles", DataType::UInt64, true),
        Field::new("eigenpairs", DataType::UInt64, true),
        Field::new("lambda_1", DataType::Float64, true),
        Field::new("worst_residual", DataType::Float64, true),
        Field::new("eigen_cache", DataType::Utf8, true),
    ];
    let mut columns = vec![
        text(&|m| Some(m.id.clone())),
        text(&|m| Some(m.source.display().to_string())),
        text(&|m| {
            Some(match m.status {
                MeshStatus::Done => "done".into(),
                MeshStatus::Cached => "cached".into(),
                MeshStatus::Failed { .. } => "failed".into(),
            })
        }),
        text(&|m| failed(m).map(|f| f.0)),
        text(&|m| failed(m).map(|f| f.1)),
        count(&|s| s.vertices as u64),
        count(&|s| s.faces as u64),
        count(&|s| s.report.vertices as u64),
        count(&|s| s.report.triangles as u64),
        count(&|s| s.eigenvalues.len() as u64),
        real(&|s| s.eigenvalues.get(1).copied()),
        real(&|s| Some(s.eigenbasis.worst_residual)),
        text(&|m| {
            m.summary.as_ref().map(|s| match &s.eigenbasis.cache {
                CacheOutcome::Disabled => "disabled".into(),
                CacheOutcome::Hit => "hit".into(),
                CacheOutcome::Miss => "miss".into(),
                CacheOutcome::Recomputed { .. } => "recomputed".into(),
            })
        }),
    ];
    for stage in STAGES {
        fields.push(Field::new(format!("{stage}_s"), DataType::Float64, true));
        columns.push(real(&|s| s.timings.get(stage).copied()));
    }
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)
        .map_err(std::io::Error::other)?;
    let path = out.join("run.arrow");
    write_arrow_file(&path, &batch)?;
    Ok(path)
}
