//! A results folder as `diffsym run` writes it (DESIGN.md §4), or as another tool writes a
//! minimal one: `OUT/<mesh-id>/summary.json` with at least `mesh` (the input path; unknown
//! fields are ignored) and, beside it, the predicted map of the best non-identity symmetry
//! as `best.corr` (SHREC'16 surface points) or `map.txt` (a plain vertex map).
//!
//! A summary's `mesh` is used as written when that file exists, else under the data folder
//! (for tools that record data-relative paths). The mesh's name in the data folder (e.g.
//! `tosca/cat0.off`) picks its ground truth through
//! [`SymmetryGroundTruth::path_for`] and its group in the aggregates.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use diffsym_loader::ground_truth::SymmetryGroundTruth;
use faer::Par;

use crate::EvaluationError;
use crate::maps::{IndexBase, PredictedMap, read_corr, read_truth, read_vertex_map};
use crate::report::MeshEvaluation;
use crate::score::{ScoreParams, ScoringMesh, score};

/// The fields of a `summary.json` that scoring reads.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct RunSummary {
    /// The input mesh file.
    pub mesh: PathBuf,
    /// Input vertex count, checked against the mesh when present.
    #[serde(default)]
    pub vertices: Option<usize>,
    /// Seconds the run took, as a tool that records one total writes it.
    #[serde(default)]
    pub seconds: Option<f64>,
    /// Seconds per stage, as `diffsym run` writes them.
    #[serde(default)]
    pub timings: Option<BTreeMap<String, f64>>,
    /// The run's symmetries, the identity first, as `diffsym run` writes them.
    #[serde(default)]
    pub symmetries: Vec<SummarySymmetry>,
}

/// The part of a summary's symmetry that scoring reads.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct SummarySymmetry {
    /// `[vertex, image_vertex]` per representative, input indices.
    #[serde(default)]
    pub pairs: Vec<[u32; 2]>,
}

impl RunSummary {
    /// Reads and parses one `summary.json`.
    pub fn read(path: &Path) -> Result<Self, EvaluationError> {
        let text = std::fs::read_to_string(path).map_err(|source| EvaluationError::Io {
            path: path.to_owned(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| EvaluationError::Summary {
            path: path.to_owned(),
            message: e.to_string(),
        })
    }

    /// The representatives of the run's search (the first symmetry's vertices), input
    /// indices; empty when the summary lists none.
    pub fn representatives(&self) -> Vec<u32> {
        self.symmetries
            .first()
            .map(|s| s.pairs.iter().map(|&[v, _]| v).collect())
            .unwrap_or_default()
    }

    /// The run's seconds: `seconds`, else the sum of `timings`, else none.
    pub fn run_seconds(&self) -> Option<f64> {
        self.seconds
            .or_else(|| self.timings.as_ref().map(|t| t.values().sum()))
    }
}

/// A predicted map file and its format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MapFile {
    /// SHREC'16 correspondence: `face u v w` per input vertex, faces 1-based.
    Corr(PathBuf),
    /// One image vertex index per input vertex.
    Vertices(PathBuf),
}

impl MapFile {
    /// The file.
    pub fn path(&self) -> &Path {
        match self {
            MapFile::Corr(path) | MapFile::Vertices(path) => path,
        }
    }

    /// Picks the format from the extension: `.corr` is SHREC'16, anything else a vertex map.
    pub fn from_path(path: &Path) -> Self {
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("corr"))
        {
            MapFile::Corr(path.to_owned())
        } else {
            MapFile::Vertices(path.to_owned())
        }
    }
}

/// How the indices of plain maps count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexBases {
    /// Of predicted vertex maps (`map.txt`).
    pub map: IndexBase,
    /// Of ground-truth files. TOSCA and SHREC'16 are 1-based.
    pub truth: IndexBase,
}

impl Default for IndexBases {
    fn default() -> Self {
        Self {
            map: IndexBase::Zero,
            truth: IndexBase::One,
        }
    }
}

/// Everything needed to score one mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshRequest {
    /// The mesh id (its results folder's name, or the file name for a single mesh).
    pub id: String,
    /// The mesh's path in the data folder, e.g. `tosca/cat0.off`.
    pub name: String,
    /// The mesh file.
    pub mesh: PathBuf,
    /// The predicted map.
    pub map: MapFile,
    /// The ground-truth file.
    pub truth: PathBuf,
    /// Seconds the run took, if its summary says.
    pub run_seconds: Option<f64>,
    /// The input vertex count a summary promises, with the summary's path.
    pub expected_vertices: Option<(PathBuf, usize)>,
    /// Input vertices also scored one by one: the run's representatives (none: empty).
    pub points: Vec<u32>,
}

/// The subfolders of `folder` that hold a `summary.json`, sorted by name.
pub fn list_results(folder: &Path) -> Result<Vec<PathBuf>, EvaluationError> {
    let entries = std::fs::read_dir(folder).map_err(|source| EvaluationError::Io {
        path: folder.to_owned(),
        source,
    })?;
    let mut dirs = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| EvaluationError::Io {
            path: folder.to_owned(),
            source,
        })?;
        let dir = entry.path();
        if dir.join("summary.json").is_file() {
            dirs.push(dir);
        }
    }
    dirs.sort();
    Ok(dirs)
}

/// The name of `mesh` inside `data` with `/` separators: the path below `data` when it lies
/// there, else its last folder and file name (`tosca/cat0.off`).
pub fn data_relative_name(mesh: &Path, data: Option<&Path>) -> String {
    let canonical = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_owned());
    let below = data.and_then(|data| {
        canonical(mesh)
            .strip_prefix(canonical(data))
            .ok()
            .map(Path::to_owned)
    });
    let relative = below.unwrap_or_else(|| {
        let parts: Vec<_> = mesh.components().collect();
        parts[parts.len().saturating_sub(2)..].iter().collect()
    });
    relative
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

/// Builds the request for one results folder `dir`: its summary, its map (`best.corr`
/// preferred over `map.txt`), its mesh and ground truth (under `data`).
pub fn request_for(dir: &Path, data: Option<&Path>) -> Result<MeshRequest, EvaluationError> {
    let summary_path = dir.join("summary.json");
    let summary = RunSummary::read(&summary_path)?;
    let mesh = if summary.mesh.is_file() {
        summary.mesh.clone()
    } else {
        data.map(|d| d.join(&summary.mesh))
            .filter(|p| summary.mesh.is_relative() && p.is_file())
            .ok_or_else(|| EvaluationError::Summary {
                path: summary_path.clone(),
                message: format!(
                    "mesh {} not found (also looked under the data folder)",
                    summary.mesh.display()
                ),
            })?
    };
    let map = [dir.join("best.corr"), dir.join("map.txt")]
        .into_iter()
        .find(|p| p.is_file())
        .map(|p| MapFile::from_path(&p))
        .ok_or_else(|| EvaluationError::MissingMap {
            dir: dir.to_owned(),
        })?;
    let name = data_relative_name(&mesh, data);
    let truth = SymmetryGroundTruth::path_for(data.unwrap_or(Path::new(".")), &name);
    Ok(MeshRequest {
        id: dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        name,
        mesh,
        map,
        truth,
        run_seconds: summary.run_seconds(),
        points: summary.representatives(),
        expected_vertices: summary.vertices.map(|v| (summary_path, v)),
    })
}

/// Loads the mesh, reads the map and the ground truth, and scores them.
pub fn evaluate(
    request: &MeshRequest,
    bases: IndexBases,
    params: &ScoreParams,
    par: Par,
) -> Result<MeshEvaluation, EvaluationError> {
    let start = Instant::now();
    let mesh = ScoringMesh::load(&request.mesh)?;
    let n = mesh.input_vertices;
    if let Some((summary, vertices)) = &request.expected_vertices
        && *vertices != n
    {
        return Err(EvaluationError::Summary {
            path: summary.clone(),
            message: format!(
                "says {vertices} vertices, {} has {n}",
                request.mesh.display()
            ),
        });
    }
    let map = match &request.map {
        MapFile::Corr(path) => PredictedMap::SurfacePoints(read_corr(path, n, mesh.input_faces())?),
        MapFile::Vertices(path) => PredictedMap::Vertices(read_vertex_map(path, bases.map, n)?),
    };
    let truth = read_truth(&request.truth, bases.truth, n, &request.mesh)?;
    let score = score(
        &mesh,
        &truth,
        &map,
        request.map.path(),
        &request.points,
        params,
        par,
    )?;
    let seconds = start.elapsed().as_secs_f64();
    tracing::info!(mesh = %request.name, d_c = score.d_c, scored = score.scored, seconds, "evaluated");
    Ok(MeshEvaluation {
        id: request.id.clone(),
        name: request.name.clone(),
        run_seconds: request.run_seconds,
        eval_seconds: seconds,
        score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_minimal_summary_reads_and_unknown_fields_are_ignored() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.json");
        std::fs::write(
            &path,
            r#"{"mesh": "tosca/cat0.off", "seconds": 2.5, "method": "pyFM"}"#,
        )
        .unwrap();
        let summary = RunSummary::read(&path).unwrap();
        assert_eq!(summary.mesh, Path::new("tosca/cat0.off"));
        assert_eq!(summary.vertices, None);
        assert_eq!(summary.run_seconds(), Some(2.5));
        assert!(
            summary.representatives().is_empty(),
            "no symmetries, none named"
        );
        std::fs::write(
            &path,
            r#"{"mesh": "m.off", "symmetries": [{"id": 0, "pairs": [[4, 4], [9, 9]]},
                {"id": 1, "pairs": [[4, 9], [9, 4]]}]}"#,
        )
        .unwrap();
        let summary = RunSummary::read(&path).unwrap();
        assert_eq!(
            summary.representatives(),
            [4, 9],
            "the first symmetry's vertices"
        );
        std::fs::write(
            &path,
            r#"{"mesh": "m.off", "vertices": 3, "timings": {"load": 0.25, "eigen": 1.5}}"#,
        )
        .unwrap();
        assert_eq!(RunSummary::read(&path).unwrap().run_seconds(), Some(1.75));
        std::fs::write(&path, r#"{"vertices": 3}"#).unwrap();
        let e = RunSummary::read(&path).unwrap_err();
        assert!(e.to_string().contains("missing field `mesh`"), "{e}");
    }

    #[test]
    fn names_are_taken_below_the_data_folder_or_from_the_last_two_parts() {
        let data = tempfile::tempdir().unwrap();
        let mesh = data.path().join("shrec16").join("kid01.off");
        std::fs::create_dir_all(mesh.parent().unwrap()).unwrap();
        std::fs::write(&mesh, "").unwrap();
        assert_eq!(
            data_relative_name(&mesh, Some(data.path())),
            "shrec16/kid01.off"
        );
        assert_eq!(
            data_relative_name(Path::new("/elsewhere/tosca/cat0.off"), Some(data.path())),
            "tosca/cat0.off"
        );
        assert_eq!(data_relative_name(Path::new("m.off"), None), "m.off");
    }

    #[test]
    fn a_results_folder_without_a_map_is_an_error_naming_it() {
        let out = tempfile::tempdir().unwrap();
        let dir = out.path().join("m.off");
        std::fs::create_dir_all(&dir).unwrap();
        let mesh = out.path().join("m.off.off");
        std::fs::write(&mesh, "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").unwrap();
        std::fs::write(
            dir.join("summary.json"),
            format!(r#"{{"mesh": {:?}}}"#, mesh.display().to_string()),
        )
        .unwrap();
        assert_eq!(list_results(out.path()).unwrap(), vec![dir.clone()]);
        let e = request_for(&dir, None).unwrap_err();
        assert!(matches!(e, EvaluationError::MissingMap { .. }), "{e}");
        std::fs::write(dir.join("map.txt"), "0\n1\n2\n").unwrap();
        let request = request_for(&dir, None).unwrap();
        assert_eq!(request.map, MapFile::Vertices(dir.join("map.txt")));
        std::fs::write(dir.join("best.corr"), "1 1 0 0\n").unwrap();
        assert_eq!(
            request_for(&dir, None).unwrap().map,
            MapFile::Corr(dir.join("best.corr"))
        );
    }
}
