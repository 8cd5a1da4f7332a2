//! Evaluation errors. Every variant names the file and, where it applies, the 1-based line,
//! so a user can open the file at that spot; no input makes this crate panic.

use std::path::PathBuf;

/// Why one mesh could not be scored.
#[derive(Debug, thiserror::Error)]
pub enum EvaluationError {
    /// A file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line of a map file does not hold what its format says.
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// A map file has a line per vertex, but not as many lines as the mesh has vertices.
    #[error("{}: {found} map lines for a mesh of {expected} input vertices", path.display())]
    LineCount {
        /// The map file.
        path: PathBuf,
        /// Input vertices of the mesh.
        expected: usize,
        /// Map lines found (blank lines are not counted).
        found: usize,
    },
    /// A ground-truth file covers more vertices than the mesh has.
    #[error("{}: covers {found} vertices, the mesh has {expected}", path.display())]
    TruthLength {
        /// The ground-truth file.
        path: PathBuf,
        /// Input vertices of the mesh.
        expected: usize,
        /// Vertices the file covers.
        found: usize,
    },
    /// The ground-truth file of a mesh does not exist.
    #[error("{}: no ground truth for {}", path.display(), mesh.display())]
    MissingGroundTruth {
        /// Where it was looked for.
        path: PathBuf,
        /// The mesh it was looked for.
        mesh: PathBuf,
    },
    /// The ground-truth file exists but is malformed.
    #[error(transparent)]
    GroundTruth(#[from] diffsym_loader::ground_truth::GroundTruthError),
    /// A results folder of one mesh has neither `best.corr` nor `map.txt`.
    #[error("{}: no best.corr or map.txt", dir.display())]
    MissingMap {
        /// The mesh's results folder.
        dir: PathBuf,
    },
    /// A `summary.json` is malformed, or names a mesh that cannot be found.
    #[error("{}: {message}", path.display())]
    Summary {
        /// The summary file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// The mesh could not be loaded.
    #[error(transparent)]
    Load(#[from] diffsym_loader::LoadError),
    /// The mesh's operators could not be built.
    #[error("{}: {source}", path.display())]
    Laplacian {
        /// The mesh file.
        path: PathBuf,
        /// The underlying error.
        source: diffsym_laplacian::LaplacianError,
    },
    /// The geodesic distances could not be set up.
    #[error("{}: {source}", path.display())]
    Geodesic {
        /// The mesh file.
        path: PathBuf,
        /// The underlying error.
        source: diffsym_distance::DistanceError,
    },
    /// An output file could not be written.
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}
