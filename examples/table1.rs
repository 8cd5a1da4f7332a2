//! The paper's table 1 and fig. 4 on the shared data: symmetry detection with and without
//! topology change, geodesic against diffusion metric.
//!
//! Pairs (a clean mesh, the same shape with topological noise):
//! * SHREC'16: `shrec16/kid00` (null pose) against each of kids 01-14 (other poses of the same
//!   kid, with glued self-contacts), each scored against its own `kidXX_sym.txt`;
//! * TOSCA: each pose against a copy glued by `diffsym_perturb` (asymmetric contacts, seeded),
//!   scored against the class's `.sym` carried onto the copy.
//!
//! For each mesh and metric, the coarse symmetry the pipeline would choose (of the search's
//! best four non-identity ones, the screened map nearest a functional isometry) is turned
//! into a map on every vertex two
//! ways, each scored by d_C (eq. 23, heat-method geodesics):
//! * `coarse`: each vertex goes to the image of its nearest dense sample under the coarse map,
//!   nearest in the search's own metric: no other metric enters.
//! * `gmds`: the coarse map's sample images refined by GMDS in the same metric (geodesic:
//!   distances between surface points interpolated from their corners' heat-method rows, as
//!   the original GMDS does) and extended to every vertex.
//!
//! Fig. 4: the reflection plane fitted (PCA of the midpoints) to each map's (vertex, image)
//! pairs. Its error is its angle to the plane fitted to the ground-truth pairs of the same
//! mesh (the paper's "accurate reflective plane"); where the two meshes of a pair share
//! coordinates (TOSCA: the glued copy keeps every surviving vertex where it was), the rotation
//! caused by the topology change is also measured directly, clean map's plane against noisy
//! map's plane. The kids are different poses, so only the errors against each mesh's own
//! accurate plane are comparable there.
//!
//! ```sh
//! cargo run --release --example table1 -- --meshes kid01,cat0 --json table1.json
//! ```

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Parser;
use diffsym::cache::{EigenbasisCache, write_atomically};
use diffsym::evaluate::{SampleCount, parse_sample_count};
use diffsym::spectrum::{Spectrum, SpectrumError, compute_spectrum};
use diffsym_distance::{
    DiffusionEmbedding, DiffusionParams, DistanceError, Metric, MetricKind, SurfacePoint,
};
use diffsym_eigensolver::EigenParams;
use diffsym_evaluation::EvaluationError;
use diffsym_evaluation::maps::{IndexBase, PredictedMap, read_truth};
use diffsym_evaluation::score::{ScoreParams, ScoringMesh, score_maps};
use diffsym_gmds::{GmdsError, GmdsParams};
use diffsym_loader::ground_truth::{GroundTruthError, SymmetryGroundTruth};
use diffsym_loader::{LoadError, Mesh};
use diffsym_perturb::{ContactParams, FileRequest, PerturbError, PerturbParams};
use diffsym_reporter::{ReflectionPlane, ReportError, fit_reflection_plane, plane_angle_degrees};
use diffsym_search::Symmetry;
use diffsym_search::coarse::{CoarseError, CoarseParams, coarse_symmetries};
use faer::Par;
use serde::Serialize;

/// TOSCA poses with a symmetry ground truth, in table order.
const TOSCA: [&str; 12] = [
    "cat0", "cat1", "cat2", "cat3", "centaur1", "centaur2", "david1", "david2", "michael1",
    "michael2", "horse1", "horse2",
];

/// Vertices scored per mesh by default: every vertex of the SHREC'16 kids (8,845-12,000
/// scored), an evenly strided 12,000 of each TOSCA mesh. Why: the diffusion and geodesic maps
/// of a glued kid differ on 3-4 % of the vertices, so 1,000 scored vertices meet a few dozen
/// of them and the order of the two d_C can turn on which (kid02: 0.00174 / 0.00175 at 1,000,
/// 0.00186 / 0.00183 on every vertex; kid14 0.00363 / 0.00369 and 0.00380 / 0.00373).
const TABLE_SAMPLES: usize = 12_000;

/// Perturbation seeds tried per TOSCA pose, from `--seed` on.
const SEED_TRIES: u64 = 8;

/// The SHREC'16 kids with topological noise (kid00 is the clean reference).
const KIDS: std::ops::RangeInclusive<u32> = 1..=14;

/// The command line.
#[derive(Debug, Parser)]
#[command(about = "The paper's table 1 and fig. 4 on SHREC'16 and TOSCA")]
struct Args {
    /// Meshes to run (comma-separated): `kid01`, `shrec16/kid01`, `cat0`, `tosca/cat0`;
    /// default every SHREC'16 kid 01-14 and every TOSCA pose.
    #[arg(long, value_delimiter = ',')]
    meshes: Vec<String>,
    /// Which metric's rows to compute.
    #[arg(long, value_enum, default_value_t = MetricChoice::Both)]
    metric: MetricChoice,
    /// Seed of the TOSCA perturbations.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Contacts glued into each TOSCA copy.
    #[arg(long, default_value_t = 1)]
    contacts: usize,
    /// Diffusion times t (unit-area mesh) of the diffusion metric and of GMDS
    /// (comma-separated; default the project's standard).
    #[arg(long, value_delimiter = ',')]
    times: Vec<f64>,
    /// Largest distance in space between a TOSCA contact's ends, in units of √area (the
    /// perturb crate's 0.1 finds no asymmetric contact on several poses).
    #[arg(long, default_value_t = 0.2)]
    max_gap: f64,
    /// Smallest edge-graph distance between a TOSCA contact's ends, in units of √area.
    #[arg(long, default_value_t = 0.3)]
    min_detour: f64,
    /// Vertices scored per mesh, a count or `all` (evenly strided; one geodesic field each,
    /// shared by the mesh's maps).
    #[arg(long, default_value_t = SampleCount(Some(TABLE_SAMPLES)), value_parser = parse_sample_count)]
    samples: SampleCount,
    /// The shared data folder (default: $DIFFSYM_DATA, else ../shared/data above the working
    /// directory).
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// Folder for the perturbed TOSCA copies and, unless --cache is given, the eigenbases.
    #[arg(long, value_name = "DIR", default_value = "target/table1")]
    work: PathBuf,
    /// Eigenbasis cache folder (default: WORK/eigenbases).
    #[arg(long, value_name = "DIR")]
    cache: Option<PathBuf>,
    /// Write every row as JSON to this file.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write every scored map into this folder as `<mesh>.<metric>.<coarse|gmds>.txt`: the
    /// image of each input vertex, 0-based, one per line (`diffsym eval --map` reads it).
    #[arg(long, value_name = "DIR")]
    maps: Option<PathBuf>,
}

/// The `--metric` choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum MetricChoice {
    /// Diffusion rows only.
    Diffusion,
    /// Geodesic rows only.
    Geodesic,
    /// Both.
    Both,
}

impl MetricChoice {
    /// The metrics to run, geodesic first (the paper's column order).
    fn metrics(self) -> Vec<MetricKind> {
        match self {
            MetricChoice::Diffusion => vec![MetricKind::Diffusion],
            MetricChoice::Geodesic => vec![MetricKind::Geodesic],
            MetricChoice::Both => vec![MetricKind::Geodesic, MetricKind::Diffusion],
        }
    }
}

/// Why a mesh pair could not be measured, or the run could not start.
#[derive(Debug, thiserror::Error)]
enum Table1Error {
    /// No shared data folder.
    #[error("no shared data folder: pass --data or set DIFFSYM_DATA")]
    NoData,
    /// A `--meshes` name matches no pair.
    #[error("unknown mesh {0:?} (expected kid01..kid14 or a TOSCA pose such as cat0)")]
    UnknownMesh(String),
    /// A mesh could not be loaded.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// A ground truth could not be read.
    #[error(transparent)]
    GroundTruth(#[from] GroundTruthError),
    /// Operators or eigenbasis failed.
    #[error(transparent)]
    Spectrum(#[from] SpectrumError),
    /// The coarse chain failed.
    #[error(transparent)]
    Coarse(#[from] CoarseError),
    /// The diffusion embedding could not be built.
    #[error(transparent)]
    Distance(#[from] DistanceError),
    /// GMDS failed.
    #[error(transparent)]
    Gmds(#[from] GmdsError),
    /// Scoring failed.
    #[error(transparent)]
    Evaluation(#[from] EvaluationError),
    /// The TOSCA copy could not be perturbed.
    #[error(transparent)]
    Perturb(#[from] PerturbError),
    /// A plane could not be fitted.
    #[error(transparent)]
    Report(#[from] ReportError),
    /// The search found no symmetry besides the identity.
    #[error("{0}: the search found no non-identity symmetry")]
    NoSymmetry(PathBuf),
    /// A dense sample lies on no triangle.
    #[error("{0}: a sample vertex is on no triangle")]
    SampleOffSurface(PathBuf),
    /// The JSON output could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: std::io::Error,
    },
    /// The JSON output could not be serialised.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// One row to measure: a clean mesh and its topologically noisy counterpart.
#[derive(Debug, Clone)]
struct PairSpec {
    /// Row label (`shrec16/kid01`, `tosca/cat0`).
    name: String,
    /// The clean mesh, relative to the data folder.
    clean: String,
    /// How the noisy mesh is obtained.
    noisy: Noisy,
}

/// Where the noisy mesh of a pair comes from.
#[derive(Debug, Clone)]
enum Noisy {
    /// A file of the data folder (relative path) with its own ground truth.
    Shared(String),
    /// A glued copy of the clean mesh, made here.
    Glued,
}

/// A mesh file with its ground truth, ready to measure.
#[derive(Debug, Clone)]
struct MeshFile {
    /// The mesh.
    path: PathBuf,
    /// Its symmetry ground truth (1-based).
    truth: PathBuf,
}

/// The symmetry whose maps are scored: its rank, kind and what found it ([`MapScore`]).
#[derive(Debug, Clone, Copy)]
struct ChosenSymmetry {
    rank: usize,
    kind: &'static str,
    found_by: &'static str,
}

/// One vertex map's scores.
#[derive(Debug, Clone, Serialize)]
struct MapScore {
    /// d_C (eq. 23).
    d_c: f64,
    /// Fraction of scored vertices within 0.05·√area of the truth.
    within_0_05: f64,
    /// Rank of the refined symmetry in the search's order (0 is the identity; the
    /// triangulation's own reflection comes after the search's).
    symmetry_rank: usize,
    /// Its kind (`reflection` or `other`).
    symmetry_kind: &'static str,
    /// What found it: `search`, or `triangulation` (the triangulation's own reflection,
    /// when none of the search's candidates gave a confirmed dense map; its dense map is not
    /// moved by GMDS, so its coarse and GMDS maps are the same).
    found_by: &'static str,
    /// The reflection plane fitted to the map's pairs.
    #[serde(serialize_with = "serialize_plane")]
    plane: ReflectionPlane,
    /// Its angle to the plane of the ground-truth pairs, degrees.
    plane_error_degrees: f64,
}

/// Serialises a plane as its normal, offset and RMS mirror distance.
fn serialize_plane<S: serde::Serializer>(
    plane: &ReflectionPlane,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serde::Serialize::serialize(
        &serde_json::json!({
            "normal": plane.normal,
            "offset": plane.offset,
            "rms_mirror_distance": plane.rms_mirror_distance,
        }),
        serializer,
    )
}

/// The two maps of one mesh under one metric.
#[derive(Debug, Clone, Serialize)]
struct MeshMaps {
    /// The coarse map carried to every vertex by the nearest dense sample.
    coarse: MapScore,
    /// The coarse map refined by (diffusion) GMDS and extended.
    gmds: MapScore,
    /// Seconds for the coarse chain.
    coarse_seconds: f64,
    /// Seconds for GMDS and its extension.
    gmds_seconds: f64,
    /// Seconds for scoring every map of the mesh (all metrics together).
    score_seconds: f64,
}

/// One metric's two vertex maps of a mesh (an image vertex per cleaned vertex), before they
/// are scored.
struct MetricMaps {
    /// The coarse map carried to every vertex by the nearest dense sample.
    coarse: Vec<u32>,
    /// The coarse map refined by GMDS and extended.
    gmds: Vec<u32>,
    /// The symmetry they come from.
    symmetry: ChosenSymmetry,
    /// Seconds for the coarse chain.
    coarse_seconds: f64,
    /// Seconds for GMDS and its extension.
    gmds_seconds: f64,
}

/// What scoring one map measured.
struct Scores {
    /// d_C (eq. 23).
    d_c: f64,
    /// Fraction of scored vertices within 0.05·√area of the truth.
    within_0_05: f64,
    /// The reflection plane fitted to the map's pairs.
    plane: ReflectionPlane,
}

/// Without against with topology change, for one map kind.
#[derive(Debug, Clone, Serialize)]
struct Comparison {
    /// d_C on the clean mesh.
    without: f64,
    /// d_C on the noisy mesh.
    with: f64,
    /// (with − without) / without, per cent: the loss of accuracy.
    change_percent: f64,
    /// Plane error against the accurate plane on the clean mesh, degrees.
    plane_error_without: f64,
    /// The same on the noisy mesh (fig. 4).
    plane_error_with: f64,
    /// Angle between the clean and the noisy map's planes, degrees, where the meshes share
    /// coordinates.
    plane_rotation: Option<f64>,
}

impl Comparison {
    /// Compares the clean mesh's map with the noisy mesh's.
    fn of(clean: &MapScore, noisy: &MapScore, same_coordinates: bool) -> Self {
        Self {
            without: clean.d_c,
            with: noisy.d_c,
            change_percent: 100.0 * (noisy.d_c - clean.d_c) / clean.d_c,
            plane_error_without: clean.plane_error_degrees,
            plane_error_with: noisy.plane_error_degrees,
            plane_rotation: same_coordinates
                .then(|| plane_angle_degrees(&clean.plane, &noisy.plane)),
        }
    }
}

/// One metric's part of a row.
#[derive(Debug, Clone, Serialize)]
struct MetricRow {
    /// `geodesic` or `diffusion`.
    metric: String,
    /// Coarse maps compared.
    coarse: Comparison,
    /// GMDS maps compared.
    gmds: Comparison,
    /// Everything measured on the clean mesh.
    clean: MeshMaps,
    /// Everything measured on the noisy mesh.
    noisy: MeshMaps,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
struct Row {
    /// Label.
    mesh: String,
    /// Clean mesh file.
    clean: PathBuf,
    /// Noisy mesh file.
    noisy: Option<PathBuf>,
    /// Euler characteristic of the clean and the noisy mesh (cleaned).
    euler_characteristic: Option<[i64; 2]>,
    /// Whether the two meshes share coordinates (plane rotation measured directly).
    same_coordinates: bool,
    /// The perturbation seed of a glued copy (`--seed` or the first later one that found
    /// the contacts).
    seed: Option<u64>,
    /// Per metric.
    metrics: Vec<MetricRow>,
    /// Why the row is missing, if it is.
    error: Option<String>,
}

/// A mesh loaded with everything both metrics need.
struct Prepared {
    /// The cleaned mesh.
    mesh: Mesh,
    /// Its operators and eigenbasis.
    spectrum: Spectrum,
    /// The mesh as the scorer sees it.
    scoring: ScoringMesh,
    /// Ground truth over input vertices.
    truth_input: Vec<Option<u32>>,
    /// The plane of the ground-truth pairs.
    truth_plane: ReflectionPlane,
}

/// Runs the measurements, keeping per-file results so a clean mesh shared by several rows
/// (kid00) is measured once per metric.
struct Runner {
    /// Eigenbasis cache.
    cache: EigenbasisCache,
    /// Scoring parameters.
    score: ScoreParams,
    /// Diffusion times of the metric and of GMDS.
    diffusion: DiffusionParams,
    /// Results per (mesh file, metric).
    done: HashMap<(PathBuf, String), MeshMaps>,
    /// Folder the scored maps are written to, where asked.
    maps: Option<PathBuf>,
}

impl Runner {
    /// Loads a mesh, its spectrum (through the cache) and its ground truth.
    fn prepare(&self, file: &MeshFile) -> Result<Prepared, Table1Error> {
        let mesh = diffsym_loader::load_mesh(&file.path)?;
        let spectrum =
            compute_spectrum(&mesh, &EigenParams::default(), Some(&self.cache), Par::Seq)?;
        let scoring = ScoringMesh::load(&file.path)?;
        let truth_input = read_truth(
            &file.truth,
            IndexBase::One,
            scoring.input_vertices,
            &file.path,
        )?;
        let partner = SymmetryGroundTruth::read(&file.truth)?.on_cleaned(&mesh);
        let pairs: Vec<(u32, u32)> = partner
            .iter()
            .enumerate()
            .filter_map(|(v, p)| p.map(|p| (v as u32, p)))
            .collect();
        let truth_plane = fit_reflection_plane(&mesh.positions, &pairs)?;
        Ok(Prepared {
            mesh,
            spectrum,
            scoring,
            truth_input,
            truth_plane,
        })
    }

    /// The results of `file` under each of `metrics`, computed where not done before. Every
    /// map of the mesh is scored in one pass ([`score_maps`]: one geodesic field per true
    /// partner, shared by the maps).
    fn measure(
        &mut self,
        file: &MeshFile,
        metrics: &[MetricKind],
    ) -> Result<Vec<MeshMaps>, Table1Error> {
        let key = |m: MetricKind| (file.path.clone(), m.to_string());
        let missing: Vec<MetricKind> = metrics
            .iter()
            .copied()
            .filter(|&m| !self.done.contains_key(&key(m)))
            .collect();
        if !missing.is_empty() {
            let p = self.prepare(file)?;
            let made = missing
                .iter()
                .map(|&metric| self.maps(&p, metric))
                .collect::<Result<Vec<_>, _>>()?;
            let clock = Instant::now();
            let maps: Vec<(MetricKind, &str, &[u32])> = missing
                .iter()
                .zip(&made)
                .flat_map(|(&metric, m)| {
                    [
                        (metric, "coarse", m.coarse.as_slice()),
                        (metric, "gmds", m.gmds.as_slice()),
                    ]
                })
                .collect();
            let mut scores = self.score_maps(&p, &maps)?.into_iter();
            let score_seconds = clock.elapsed().as_secs_f64();
            for (&metric, m) in missing.iter().zip(made) {
                let (Some(coarse), Some(gmds)) = (scores.next(), scores.next()) else {
                    break;
                };
                let with = |score: Scores| MapScore {
                    d_c: score.d_c,
                    within_0_05: score.within_0_05,
                    symmetry_rank: m.symmetry.rank,
                    symmetry_kind: m.symmetry.kind,
                    found_by: m.symmetry.found_by,
                    plane_error_degrees: plane_angle_degrees(&score.plane, &p.truth_plane),
                    plane: score.plane,
                };
                let maps = MeshMaps {
                    coarse: with(coarse),
                    gmds: with(gmds),
                    coarse_seconds: m.coarse_seconds,
                    gmds_seconds: m.gmds_seconds,
                    score_seconds,
                };
                self.done.insert(key(metric), maps);
            }
        }
        Ok(metrics
            .iter()
            .filter_map(|&m| self.done.get(&key(m)).cloned())
            .collect())
    }

    /// Coarse symmetries under `metric` and the chosen symmetry's two vertex maps.
    fn maps(&self, p: &Prepared, metric: MetricKind) -> Result<MetricMaps, Table1Error> {
        let mesh = &p.mesh;
        let params = CoarseParams {
            metric,
            diffusion: self.diffusion.clone(),
            ..CoarseParams::default()
        };
        let clock = Instant::now();
        let coarse = coarse_symmetries(
            &mesh.positions,
            &mesh.triangles,
            &p.spectrum.operators,
            &p.spectrum.basis,
            &params,
            Par::Seq,
        )?;
        let coarse_seconds = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let diffsym_search::coarse::Coarse {
            cache,
            sampling,
            distances,
            result,
            ..
        } = coarse;
        // GMDS measures in the search's metric: under geodesics with corner distances
        // interpolated from the heat method's rows, the samples' distances as targets.
        let heat = match cache.into_metric() {
            Metric::Geodesic(heat) => Some(heat),
            Metric::Diffusion(_) => None,
        };
        let geodesic = heat.as_deref().map(|heat| diffsym_gmds::GeodesicSamples {
            heat,
            targets: &distances,
        });
        let sources = &sampling.points;
        let surface = diffsym_gmds::Surface::new(mesh.positions.len(), &mesh.triangles);
        let embedding = DiffusionEmbedding::new(&p.spectrum.basis, &params.diffusion)?;
        let coarse_map = |s: &Symmetry| -> Result<Vec<SurfacePoint>, Table1Error> {
            s.dense_map
                .iter()
                .map(|&q| {
                    surface
                        .vertex_point(sources[q as usize])
                        .ok_or_else(|| Table1Error::SampleOffSurface(p.scoring.source.clone()))
                })
                .collect()
        };
        // As the pipeline chooses (`diffsym_gmds::choose_dense_maps`): the best few
        // non-identity symmetries screened, the ones whose screened maps are nearest a
        // functional isometry refined, and of those the best dense map.
        let candidates = result
            .symmetries
            .iter()
            .skip(1)
            .map(|s| Ok((s.id, coarse_map(s)?)))
            .collect::<Result<Vec<_>, Table1Error>>()?;
        let data = diffsym_gmds::MeshData {
            embedding: &embedding,
            geodesic,
            eigenvectors: p.spectrum.basis.vectors.as_ref(),
            mass: &p.spectrum.operators.mass,
            positions: &mesh.positions,
            surface: &surface,
            sources,
            cell_area: &sampling.cell_area,
        };
        let selection = diffsym_gmds::Selection {
            refine: diffsym::pipeline::DEFAULT_REFINE,
            screen: diffsym::pipeline::DEFAULT_SCREEN,
        };
        let chosen = diffsym_gmds::choose_dense_maps(
            data,
            &candidates,
            selection,
            &GmdsParams::default(),
            Par::Seq,
        )?;
        // The triangulation's own reflection, when the choice made it a dense map, is a
        // symmetry beside the search's (as in the run's summary).
        let mut symmetries = result.symmetries;
        symmetries.extend(chosen.triangulation_symmetry(
            &distances,
            &sampling,
            diffsym_search::Surface {
                positions: &mesh.positions,
                triangles: &mesh.triangles,
            },
            &params.search,
        ));
        let triangulation = chosen.triangulation;
        let chosen = chosen
            .maps
            .into_iter()
            .next()
            .and_then(|(id, dense)| Some((symmetries.iter().find(|s| s.id == id)?, dense)));
        let (chosen, dense) =
            chosen.ok_or_else(|| Table1Error::NoSymmetry(p.scoring.source.clone()))?;
        let coarse_images: Vec<u32> = sampling
            .nearest
            .iter()
            .map(|&s| sources[chosen.dense_map[s as usize] as usize])
            .collect();
        let gmds_seconds = clock.elapsed().as_secs_f64();
        Ok(MetricMaps {
            coarse: coarse_images,
            gmds: dense.image_vertex,
            symmetry: ChosenSymmetry {
                rank: chosen.id,
                kind: chosen.kind.as_str(),
                found_by: if Some(chosen.id) == triangulation {
                    "triangulation"
                } else {
                    "search"
                },
            },
            coarse_seconds,
            gmds_seconds,
        })
    }

    /// d_C, the fraction within 0.05 and the fitted plane of each map (metric, kind, image
    /// vertex per cleaned vertex), scored together; each map is written to the maps folder
    /// where asked.
    fn score_maps(
        &self,
        p: &Prepared,
        maps: &[(MetricKind, &str, &[u32])],
    ) -> Result<Vec<Scores>, Table1Error> {
        let to_input = &p.mesh.vertex_to_input;
        let mut predicted = Vec::with_capacity(maps.len());
        for &(metric, kind, images) in maps {
            let mut on_input = vec![None; p.scoring.input_vertices];
            for (v, &w) in images.iter().enumerate() {
                on_input[to_input[v] as usize] = Some(to_input[w as usize]);
            }
            if let Some(dir) = &self.maps {
                let stem = p.scoring.source.file_stem().unwrap_or_default();
                let path = dir.join(format!("{}.{metric}.{kind}.txt", stem.to_string_lossy()));
                // An input vertex the cleaning dropped has no image: its own index stands in.
                write_atomically(&path, |file| {
                    let mut out = std::io::BufWriter::new(file);
                    for (v, image) in on_input.iter().enumerate() {
                        writeln!(out, "{}", image.unwrap_or(v as u32))?;
                    }
                    out.flush()
                })
                .map_err(|source| Table1Error::Io { path, source })?;
            }
            predicted.push(PredictedMap::Vertices(on_input));
        }
        let named: Vec<(&PredictedMap, &Path)> = predicted
            .iter()
            .map(|map| (map, p.scoring.source.as_path()))
            .collect();
        let scored = score_maps(&p.scoring, &p.truth_input, &named, &self.score, Par::Seq)?;
        maps.iter()
            .zip(scored)
            .map(|(&(_, _, images), scored)| {
                let pairs: Vec<(u32, u32)> = images
                    .iter()
                    .enumerate()
                    .map(|(v, &w)| (v as u32, w))
                    .collect();
                Ok(Scores {
                    d_c: scored.d_c,
                    within_0_05: scored.within_0_05,
                    plane: fit_reflection_plane(&p.mesh.positions, &pairs)?,
                })
            })
            .collect()
    }
}

/// Every pair, in table order: the kids, then the TOSCA poses.
fn all_pairs() -> Vec<PairSpec> {
    let kids = KIDS.map(|i| PairSpec {
        name: format!("shrec16/kid{i:02}"),
        clean: "shrec16/kid00.off".into(),
        noisy: Noisy::Shared(format!("shrec16/kid{i:02}.off")),
    });
    let tosca = TOSCA.iter().map(|pose| PairSpec {
        name: format!("tosca/{pose}"),
        clean: format!("tosca/{pose}.off"),
        noisy: Noisy::Glued,
    });
    kids.chain(tosca).collect()
}

/// The pairs `--meshes` names (all when empty), in table order.
fn selected_pairs(names: &[String]) -> Result<Vec<PairSpec>, Table1Error> {
    let pairs = all_pairs();
    if names.is_empty() {
        return Ok(pairs);
    }
    let matches = |pair: &PairSpec, name: &str| {
        pair.name == name || pair.name.rsplit('/').next() == Some(name)
    };
    if let Some(unknown) = names.iter().find(|n| !pairs.iter().any(|p| matches(p, n))) {
        return Err(Table1Error::UnknownMesh(unknown.clone()));
    }
    Ok(pairs
        .into_iter()
        .filter(|p| names.iter().any(|n| matches(p, n)))
        .collect())
}

/// The mesh file and ground truth of a data-relative mesh path.
fn shared_file(data: &Path, relative: &str) -> MeshFile {
    MeshFile {
        path: data.join(relative),
        truth: SymmetryGroundTruth::path_for(data, relative),
    }
}

/// The noisy mesh of a pair: a shared file, or a glued copy written under `work`.
fn noisy_file(
    data: &Path,
    clean: &MeshFile,
    spec: &PairSpec,
    args: &Args,
) -> Result<(MeshFile, Option<u64>), Table1Error> {
    match &spec.noisy {
        Noisy::Shared(relative) => Ok((shared_file(data, relative), None)),
        Noisy::Glued => {
            let stem = spec.name.rsplit('/').next().unwrap_or(&spec.name);
            let dir = args.work.join("perturbed");
            std::fs::create_dir_all(&dir).map_err(|source| Table1Error::Io {
                path: dir.clone(),
                source,
            })?;
            // A seed whose random screen finds too few separated contacts is followed by the
            // next ones; the seed used is part of the file name and the row.
            let mut attempt = 0;
            let (written, seed) = loop {
                let seed = args.seed + attempt;
                let output = dir.join(format!(
                    "{stem}_c{}_g{}_d{}_s{seed}.off",
                    args.contacts, args.max_gap, args.min_detour
                ));
                let params = PerturbParams {
                    contacts: ContactParams {
                        count: args.contacts,
                        asymmetric: true,
                        max_gap: args.max_gap,
                        min_detour: args.min_detour,
                        ..ContactParams::default()
                    },
                    retriangulation: None,
                    seed,
                };
                match diffsym_perturb::perturb_file(&FileRequest {
                    input: &clean.path,
                    output: &output,
                    truth: Some(&clean.truth),
                    params: &params,
                }) {
                    Err(PerturbError::NotEnoughContacts { .. }) if attempt + 1 < SEED_TRIES => {
                        attempt += 1
                    }
                    other => break (other?, seed),
                }
            };
            let truth = written
                .truth
                .ok_or_else(|| Table1Error::NoSymmetry(written.mesh.clone()))?;
            Ok((
                MeshFile {
                    path: written.mesh,
                    truth,
                },
                Some(seed),
            ))
        }
    }
}

/// Euler characteristic of a mesh as cleaned.
fn euler(path: &Path) -> Result<i64, Table1Error> {
    Ok(diffsym_loader::load_mesh(path)?
        .report
        .euler_characteristic
        .kept)
}

/// Measures one row.
fn measure_row(
    runner: &mut Runner,
    data: &Path,
    spec: &PairSpec,
    args: &Args,
    metrics: &[MetricKind],
) -> Result<Row, Table1Error> {
    let clean = shared_file(data, &spec.clean);
    let (noisy, seed) = noisy_file(data, &clean, spec, args)?;
    // A glued copy keeps every surviving vertex where it was: the same coordinates.
    let same_coordinates = seed.is_some();
    let without = runner.measure(&clean, metrics)?;
    let with = runner.measure(&noisy, metrics)?;
    let metrics = metrics
        .iter()
        .zip(without.into_iter().zip(with))
        .map(|(metric, (clean, noisy))| MetricRow {
            metric: metric.to_string(),
            coarse: Comparison::of(&clean.coarse, &noisy.coarse, same_coordinates),
            gmds: Comparison::of(&clean.gmds, &noisy.gmds, same_coordinates),
            clean,
            noisy,
        })
        .collect();
    Ok(Row {
        mesh: spec.name.clone(),
        euler_characteristic: Some([euler(&clean.path)?, euler(&noisy.path)?]),
        clean: clean.path,
        noisy: Some(noisy.path),
        same_coordinates,
        seed,
        metrics,
        error: None,
    })
}

/// Which map of a metric row a table shows.
#[derive(Debug, Clone, Copy)]
enum MapKind {
    /// The coarse map.
    Coarse,
    /// The GMDS map.
    Gmds,
}

impl MapKind {
    /// The comparison of this kind in a metric row.
    fn of(self, row: &MetricRow) -> &Comparison {
        match self {
            MapKind::Coarse => &row.coarse,
            MapKind::Gmds => &row.gmds,
        }
    }
}

/// The metric row of `metric` in a row, if it was run.
fn metric_row<'a>(row: &'a Row, metric: &str) -> Option<&'a MetricRow> {
    row.metrics.iter().find(|m| m.metric == metric)
}

/// A row's name in the tables: the mesh, and the seed of a glued copy.
fn label(row: &Row) -> String {
    match row.seed {
        Some(seed) => format!("{}@s{seed}", row.mesh),
        None => row.mesh.clone(),
    }
}

/// Prints one table 1 in the paper's layout (rows: meshes; geodesic then diffusion, each
/// without / with topology change / change).
fn print_table(rows: &[Row], kind: MapKind, title: &str) {
    println!("\n{title}");
    println!(
        "{:<16} {:>5} | {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8}",
        "", "", "geodesic", "", "", "diffusion", "", ""
    );
    println!(
        "{:<16} {:>5} | {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8}",
        "mesh", "χ", "w/o", "w/", "change", "w/o", "w/", "change"
    );
    for row in rows {
        if let Some(error) = &row.error {
            println!("{:<16} failed: {error}", row.mesh);
            continue;
        }
        let chi = row
            .euler_characteristic
            .map_or(String::new(), |[a, b]| format!("{a}→{b}"));
        let cells = |metric: &str| match metric_row(row, metric) {
            Some(m) => {
                let c = kind.of(m);
                format!(
                    "{:>8.4} {:>8.4} {:>7.0}%",
                    c.without, c.with, c.change_percent
                )
            }
            None => format!("{:>8} {:>8} {:>8}", "-", "-", "-"),
        };
        println!(
            "{:<16} {:>5} | {} | {}",
            label(row),
            chi,
            cells("geodesic"),
            cells("diffusion")
        );
    }
}

/// Prints the fig. 4 angles of one map kind.
fn print_planes(rows: &[Row], kind: MapKind, title: &str) {
    println!("\n{title}");
    println!("{:<16} | {:>23} | {:>23}", "", "geodesic", "diffusion");
    println!(
        "{:<16} | {:>7} {:>7} {:>7} | {:>7} {:>7} {:>7}",
        "mesh", "err w/o", "err w/", "rotated", "err w/o", "err w/", "rotated"
    );
    for row in rows.iter().filter(|r| r.error.is_none()) {
        let cells = |metric: &str| match metric_row(row, metric) {
            Some(m) => {
                let c = kind.of(m);
                let rotation = c
                    .plane_rotation
                    .map_or("-".to_string(), |r| format!("{r:.2}"));
                format!(
                    "{:>7.2} {:>7.2} {:>7}",
                    c.plane_error_without, c.plane_error_with, rotation
                )
            }
            None => format!("{:>7} {:>7} {:>7}", "-", "-", "-"),
        };
        println!(
            "{:<16} | {} | {}",
            row.mesh,
            cells("geodesic"),
            cells("diffusion")
        );
    }
}

/// Prints how the measured rows stand against the goals (diffusion loss ≤ 15 % and no worse
/// than geodesic; plane rotation ≤ 1°).
fn print_goals(rows: &[Row], kind: MapKind, label: &str) {
    let measured: Vec<&Row> = rows.iter().filter(|r| r.error.is_none()).collect();
    let diffusion: Vec<&Comparison> = measured
        .iter()
        .filter_map(|r| metric_row(r, "diffusion").map(|m| kind.of(m)))
        .collect();
    if diffusion.is_empty() {
        return;
    }
    let within = diffusion
        .iter()
        .filter(|c| c.change_percent <= 15.0)
        .count();
    let worst = diffusion
        .iter()
        .map(|c| c.change_percent)
        .fold(f64::NEG_INFINITY, f64::max);
    println!(
        "{label}: diffusion loss ≤ 15 % on {within} of {} meshes (worst {worst:.0} %)",
        diffusion.len()
    );
    let both: Vec<(&str, &Comparison, &Comparison)> = measured
        .iter()
        .filter_map(|r| {
            Some((
                r.mesh.as_str(),
                kind.of(metric_row(r, "geodesic")?),
                kind.of(metric_row(r, "diffusion")?),
            ))
        })
        .collect();
    if !both.is_empty() {
        let worse: Vec<&str> = both
            .iter()
            .filter(|(_, g, d)| d.change_percent > g.change_percent)
            .map(|(m, _, _)| *m)
            .collect();
        println!(
            "{label}: diffusion loses more than geodesic on {} of {} meshes{}",
            worse.len(),
            both.len(),
            if worse.is_empty() {
                String::new()
            } else {
                format!(" ({})", worse.join(", "))
            }
        );
    }
    let rotations: Vec<f64> = diffusion.iter().filter_map(|c| c.plane_rotation).collect();
    if !rotations.is_empty() {
        let small = rotations.iter().filter(|&&r| r <= 1.0).count();
        let largest = rotations.iter().copied().fold(0.0, f64::max);
        println!(
            "{label}: diffusion plane rotated ≤ 1° on {small} of {} glued copies (largest {largest:.2}°)",
            rotations.len()
        );
    }
}

/// Parses the command line, measures the rows, prints the tables, writes the JSON.
fn run() -> Result<(), Table1Error> {
    let args = Args::parse();
    let data = args
        .data
        .clone()
        .or_else(diffsym_loader::shared_data_dir)
        .ok_or(Table1Error::NoData)?;
    let pairs = selected_pairs(&args.meshes)?;
    let metrics = args.metric.metrics();
    let mut runner = Runner {
        cache: EigenbasisCache::new(
            args.cache
                .clone()
                .unwrap_or_else(|| args.work.join("eigenbases")),
        ),
        score: ScoreParams {
            samples: args.samples.0,
            ..ScoreParams::default()
        },
        diffusion: if args.times.is_empty() {
            DiffusionParams::default()
        } else {
            DiffusionParams {
                times: args.times.clone(),
            }
        },
        done: HashMap::new(),
        maps: args.maps.clone(),
    };
    if let Some(dir) = &runner.maps {
        std::fs::create_dir_all(dir).map_err(|source| Table1Error::Io {
            path: dir.clone(),
            source,
        })?;
    }
    let mut rows = Vec::new();
    for spec in &pairs {
        let clock = Instant::now();
        let row = measure_row(&mut runner, &data, spec, &args, &metrics).unwrap_or_else(|e| Row {
            mesh: spec.name.clone(),
            clean: data.join(&spec.clean),
            noisy: None,
            euler_characteristic: None,
            same_coordinates: false,
            seed: None,
            metrics: Vec::new(),
            error: Some(e.to_string()),
        });
        eprintln!(
            "{}: {} ({:.1} s)",
            spec.name,
            row.error.as_deref().unwrap_or("done"),
            clock.elapsed().as_secs_f64()
        );
        rows.push(row);
    }
    println!(
        "d_C (eq. 23, geodesic error over the diameter, {} scored vertices a mesh). \
         w/o: clean mesh (SHREC'16: kid00), w/: with topology change (SHREC'16: the kid; \
         TOSCA: {} glued contact(s), max gap {}, min detour {}, seed {} or the next that finds them, shown as @sN); change = (w/ − w/o) / w/o; χ: Euler \
         characteristic w/o → w/; diffusion times {:?}.",
        args.samples,
        args.contacts,
        args.max_gap,
        args.min_detour,
        args.seed,
        runner.diffusion.times
    );
    print_table(
        &rows,
        MapKind::Coarse,
        "Table 1, coarse maps (each metric alone: the search's map, every vertex sent with its nearest sample in that metric)",
    );
    print_table(
        &rows,
        MapKind::Gmds,
        "Table 1, GMDS maps (each metric's coarse map refined by GMDS in that metric and extended to every vertex)",
    );
    print_planes(
        &rows,
        MapKind::Coarse,
        "Fig. 4, coarse maps: reflection-plane angles in degrees (err: against the plane of the ground-truth pairs of the same mesh; rotated: clean map's plane against noisy map's, where they share coordinates)",
    );
    print_planes(&rows, MapKind::Gmds, "Fig. 4, GMDS maps: the same angles");
    println!();
    print_goals(&rows, MapKind::Coarse, "coarse");
    print_goals(&rows, MapKind::Gmds, "gmds");
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&serde_json::json!({
            "samples": args.samples.0,
            "seed": args.seed,
            "contacts": args.contacts,
            "max_gap": args.max_gap,
            "min_detour": args.min_detour,
            "diffusion_times": runner.diffusion.times,
            "rows": rows,
        }))?;
        std::fs::write(path, text).map_err(|source| Table1Error::Io {
            path: path.clone(),
            source,
        })?;
    }
    Ok(())
}

/// Entry point: prints the error and exits with status 1 on failure.
fn main() {
    if let Err(e) = run() {
        eprintln!("table1: {e}");
        std::process::exit(1);
    }
}
