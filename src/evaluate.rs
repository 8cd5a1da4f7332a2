//! `diffsym eval`: a results folder (or one mesh, map and ground truth) scored with
//! [`diffsym_evaluation`], one mesh at a time; a mesh that fails is reported and the others go
//! on. The caller prints [`render_table`] or the report as JSON.

use std::path::{Path, PathBuf};

use diffsym_evaluation::EvaluationError;
use diffsym_evaluation::maps::{IndexBase, read_truth};
use diffsym_evaluation::report::{
    Aggregate, MeshEvaluation, aggregate, write_curves_csv, write_eval_csv,
};
use diffsym_evaluation::results::{
    IndexBases, MapFile, MeshRequest, data_relative_name, evaluate, list_results, request_for,
};
use diffsym_evaluation::score::{DEFAULT_SAMPLES, ScoreParams};
use diffsym_loader::ground_truth::SymmetryGroundTruth;
use faer::Par;

/// The command line of `diffsym eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Results folder of `diffsym run` (`OUT/<mesh-id>/summary.json` with `best.corr` or `map.txt`).
    #[arg(required_unless_present = "mesh", conflicts_with = "mesh")]
    pub results: Option<PathBuf>,
    /// One mesh to score instead of a folder (with --map, and --truth or --data).
    #[arg(long, requires = "map")]
    pub mesh: Option<PathBuf>,
    /// The predicted map of --mesh: `.corr` (SHREC'16 surface points) or a vertex map.
    #[arg(long, requires = "mesh")]
    pub map: Option<PathBuf>,
    /// The ground truth of --mesh (default: found under --data by the mesh's name).
    #[arg(long, requires = "mesh")]
    pub truth: Option<PathBuf>,
    /// The shared data folder holding the meshes' ground truth (default: $DIFFSYM_DATA,
    /// else ../shared/data above the working directory).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Where to write eval.csv and curves.csv (default: the results folder; for --mesh,
    /// nowhere unless given).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Vertices scored per mesh, evenly strided, or `all` (one geodesic field each).
    #[arg(long, default_value_t = SampleCount(Some(DEFAULT_SAMPLES)), value_parser = parse_sample_count)]
    pub samples: SampleCount,
    /// Whether indices in plain predicted maps (map.txt) count from 0 (-1: no image) or 1
    /// (0: no image).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=1))]
    pub map_base: u8,
    /// Whether indices in ground-truth files count from 0 or 1 (TOSCA, SHREC'16: 1).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(0..=1))]
    pub truth_base: u8,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// How many vertices to score per mesh: `Some(n)`, or `None` for all.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleCount(pub Option<usize>);

impl std::fmt::Display for SampleCount {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(n) => write!(f, "{n}"),
            None => f.write_str("all"),
        }
    }
}

/// Parses `--samples`: a positive count or `all`.
pub fn parse_sample_count(text: &str) -> Result<SampleCount, String> {
    if text.eq_ignore_ascii_case("all") {
        return Ok(SampleCount(None));
    }
    match text.parse::<usize>() {
        Ok(n) if n > 0 => Ok(SampleCount(Some(n))),
        _ => Err(format!("{text:?} is neither a positive count nor `all`")),
    }
}

fn base(value: u8) -> IndexBase {
    if value == 0 {
        IndexBase::Zero
    } else {
        IndexBase::One
    }
}

/// A mesh that could not be scored, and why.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MeshFailure {
    /// The mesh id (results folder name, or the mesh file).
    pub id: String,
    /// The error, naming the file and line.
    pub error: String,
}

/// Everything `diffsym eval` found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EvalReport {
    /// Vertices scored per mesh (`None`: all).
    pub samples: Option<usize>,
    /// Meshes scored, in id order.
    pub meshes: Vec<MeshEvaluation>,
    /// Meshes that failed.
    pub failures: Vec<MeshFailure>,
    /// Aggregates: all meshes, then each folder prefix.
    pub aggregates: Vec<Aggregate>,
    /// Where eval.csv, curves.csv and curves.png were written, if anywhere.
    pub written_to: Option<PathBuf>,
}

/// One Princeton curve per group of meshes (their folder prefix) and one over all, each the
/// mean of its meshes' curves; a single mesh draws its own.
fn group_curves(meshes: &[MeshEvaluation]) -> Vec<diffsym_reporter::plots::ErrorCurve> {
    let mean = |label: String, members: &[&MeshEvaluation]| {
        let thresholds = members[0].score.curve.thresholds.clone();
        let fractions = (0..thresholds.len())
            .map(|t| {
                members
                    .iter()
                    .map(|m| m.score.curve.fractions.get(t).copied().unwrap_or(0.0))
                    .sum::<f64>()
                    / members.len() as f64
            })
            .collect();
        diffsym_reporter::plots::ErrorCurve {
            label,
            thresholds,
            fractions,
        }
    };
    let all: Vec<&MeshEvaluation> = meshes.iter().collect();
    if all.len() == 1 {
        return vec![mean(all[0].name.clone(), &all)];
    }
    let mut groups: Vec<&str> = meshes.iter().map(MeshEvaluation::group).collect();
    groups.sort_unstable();
    groups.dedup();
    let mut curves = Vec::new();
    if !all.is_empty() {
        curves.push(mean(format!("all ({})", all.len()), &all));
    }
    if groups.len() > 1 {
        for group in groups {
            let members: Vec<&MeshEvaluation> =
                meshes.iter().filter(|m| m.group() == group).collect();
            curves.push(mean(format!("{group} ({})", members.len()), &members));
        }
    }
    curves
}

/// Why `diffsym eval` could not run at all (a single mesh's failure is a [`MeshFailure`]).
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The results folder cannot be listed.
    #[error(transparent)]
    Results(EvaluationError),
    /// The output files could not be written.
    #[error(transparent)]
    Output(EvaluationError),
    /// The curves' picture could not be drawn or written.
    #[error("{}: {source}", path.display())]
    Picture {
        /// The picture.
        path: PathBuf,
        /// The underlying error.
        source: diffsym_reporter::ReportError,
    },
    /// The output folder could not be created.
    #[error("{}: cannot create: {source}", path.display())]
    OutputFolder {
        /// The folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// The data folder holding the ground truth: `given`, else `$DIFFSYM_DATA`, else
/// `../shared/data` above the working directory (`diffsym eval --data` and `diffsym run
/// --data`); `None` when there is none.
pub fn data_folder(given: Option<PathBuf>) -> Option<PathBuf> {
    given.or_else(diffsym_loader::shared_data_dir)
}

/// The mesh file's name in the data folder (e.g. `tosca/cat0.off`; without a data folder,
/// its last folder and file name) and the ground-truth file that name picks there
/// (`tosca/cat.sym`; without a data folder, relative to the working directory), whether or
/// not it exists: the lookup of `diffsym eval` and of `diffsym run`'s plane angles.
pub fn ground_truth_path(mesh: &Path, data: Option<&Path>) -> (String, PathBuf) {
    let name = data_relative_name(mesh, data);
    let truth = SymmetryGroundTruth::path_for(data.unwrap_or(Path::new(".")), &name);
    (name, truth)
}

/// A mesh's symmetry ground truth as found in the data folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FoundGroundTruth {
    /// The file it was read from.
    pub path: PathBuf,
    /// Each input vertex's partner (0-based), `None` where the file gives none.
    pub partner: Vec<Option<u32>>,
}

/// The symmetry ground truth of the mesh file `mesh` (of `input_vertices` vertices) under
/// `data`, found as `diffsym eval` finds it and read 1-based as the shared data is;
/// `Ok(None)` when the data folder has no file for it.
pub fn find_ground_truth(
    mesh: &Path,
    input_vertices: usize,
    data: &Path,
) -> Result<Option<FoundGroundTruth>, EvaluationError> {
    let (_, path) = ground_truth_path(mesh, Some(data));
    if !path.is_file() {
        return Ok(None);
    }
    let partner = read_truth(&path, IndexBase::One, input_vertices, mesh)?;
    Ok(Some(FoundGroundTruth { path, partner }))
}

/// Runs `diffsym eval` as `args` say: scores every mesh, writes eval.csv and curves.csv
/// (atomically) where they go, and returns the report.
pub fn run_eval(args: &EvalArgs, par: Par) -> Result<EvalReport, EvalError> {
    let data = data_folder(args.data.clone());
    let bases = IndexBases {
        map: base(args.map_base),
        truth: base(args.truth_base),
    };
    let params = ScoreParams {
        samples: args.samples.0,
        ..ScoreParams::default()
    };
    let mut meshes = Vec::new();
    let mut failures = Vec::new();
    let mut score = |id: String, request: Result<MeshRequest, EvaluationError>| match request
        .and_then(|r| evaluate(&r, bases, &params, par))
    {
        Ok(evaluation) => meshes.push(evaluation),
        Err(e) => {
            tracing::warn!(mesh = %id, error = %e, "mesh not scored");
            failures.push(MeshFailure {
                id,
                error: e.to_string(),
            });
        }
    };
    let out = match (&args.results, &args.mesh, &args.map) {
        (_, Some(mesh), Some(map)) => {
            let (name, found) = ground_truth_path(mesh, data.as_deref());
            let truth = args.truth.clone().unwrap_or(found);
            let request = MeshRequest {
                id: name.replace('/', "__"),
                name,
                mesh: mesh.clone(),
                map: MapFile::from_path(map),
                truth,
                run_seconds: None,
                expected_vertices: None,
                points: Vec::new(),
            };
            score(request.id.clone(), Ok(request));
            args.out.clone()
        }
        (Some(folder), _, _) => {
            for dir in list_results(folder).map_err(EvalError::Results)? {
                let id = dir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                score(id, request_for(&dir, data.as_deref()));
            }
            Some(args.out.clone().unwrap_or_else(|| folder.clone()))
        }
        _ => None,
    };
    if let Some(out) = &out {
        std::fs::create_dir_all(out).map_err(|source| EvalError::OutputFolder {
            path: out.clone(),
            source,
        })?;
        write_eval_csv(&out.join("eval.csv"), &meshes).map_err(EvalError::Output)?;
        write_curves_csv(&out.join("curves.csv"), &meshes).map_err(EvalError::Output)?;
        if !meshes.is_empty() {
            let path = out.join("curves.png");
            diffsym_reporter::plots::write_error_curves_png(
                &path,
                &group_curves(&meshes),
                "Princeton error curves (mean over meshes)",
            )
            .map_err(|source| EvalError::Picture { path, source })?;
        }
    }
    Ok(EvalReport {
        samples: params.samples,
        aggregates: aggregate(&meshes),
        meshes,
        failures,
        written_to: out,
    })
}

/// The human table: a line per mesh (d_C, the Princeton curve at 0.05 and 0.1, the Kim
/// rate, vertices scored and left out, seconds), a line per failure, mean and median per
/// aggregate group.
pub fn render_table(report: &EvalReport) -> String {
    let mut text = format!(
        "{:<28} {:>8} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>7} {:>9}\n",
        "mesh", "d_C", "@0.05", "@0.1", "Kim", "scored", "left out", "run s", "eval s", "reps@0.05"
    );
    for e in &report.meshes {
        let s = &e.score;
        let left = s.input_vertices - s.eligible;
        let run = e.run_seconds.map_or("-".to_string(), |t| format!("{t:.2}"));
        let reps = s.representatives.as_ref().map_or("-".to_string(), |r| {
            let scored = r.errors.iter().flatten().count();
            let within = r.errors.iter().flatten().filter(|&&e| e <= 0.05).count();
            format!("{within}/{scored}")
        });
        text.push_str(&format!(
            "{:<28} {:>8.4} {:>7.3} {:>7.3} {:>7.3} {:>7} {:>8} {:>8} {:>7.2} {:>9}\n",
            e.name,
            s.d_c,
            s.within_0_05,
            s.within_0_1,
            s.correspondence_rate,
            s.scored,
            left,
            run,
            e.eval_seconds,
            reps
        ));
    }
    for f in &report.failures {
        text.push_str(&format!("{:<28} FAILED: {}\n", f.id, f.error));
    }
    for a in &report.aggregates {
        let label = format!("{} ({} meshes)", a.group, a.meshes);
        for (kind, pick) in [
            (
                "mean",
                (|s: &diffsym_evaluation::report::Spread| s.mean) as fn(&_) -> f64,
            ),
            ("median", |s| s.median),
        ] {
            text.push_str(&format!(
                "{:<21} {:<6} {:>8.4} {:>7.3} {:>7.3} {:>7.3}\n",
                label,
                kind,
                pick(&a.d_c),
                pick(&a.within_0_05),
                pick(&a.within_0_1),
                pick(&a.correspondence_rate)
            ));
        }
        if let Some(r) = &a.representatives {
            text.push_str(&format!(
                "{label:<21} reflection first (>= 2/3 of the representatives within 0.1) on {} of {}; \
                 their representatives within 0.05: {:.3}\n",
                r.reflection_first, r.meshes, r.within_0_05
            ));
        }
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_counts_are_positive_or_all() {
        assert_eq!(parse_sample_count("500"), Ok(SampleCount(Some(500))));
        assert_eq!(parse_sample_count("ALL"), Ok(SampleCount(None)));
        assert!(parse_sample_count("0").is_err());
        assert!(parse_sample_count("-3").is_err());
        assert_eq!(SampleCount(None).to_string(), "all");
    }
}
