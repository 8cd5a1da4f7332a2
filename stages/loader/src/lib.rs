//! Loader stage of diffsym: reads triangle meshes from PLY, OBJ and OFF files and cleans
//! them into the one connected, deduplicated triangle mesh that the later stages analyse.
//!
//! * [`load_mesh`] = [`read_mesh`] (parse, triangulate, validate; input indices kept) then
//!   [`clean`] (drop degenerate and duplicate triangles and unreferenced vertices, measure
//!   the topology, keep the largest connected component).
//! * [`parse_ply`], [`parse_obj`], [`parse_off`] do the parsing on bytes, for tests.
//! * Every decision is counted in the [`CleaningReport`]; every failure is a [`LoadError`]
//!   that names the file and the line / element in it. No input makes this crate panic.

#![warn(missing_docs)]

mod clean;
mod error;
pub mod ground_truth;
mod obj;
mod off;
mod ply;
pub mod procedural;
mod report;
mod text;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use clean::{ZERO_AREA_RELATIVE, clean};
pub use error::{EndOf, LoadError, Location};
pub use obj::parse_obj;
pub use off::parse_off;
pub use ply::parse_ply;
pub use report::{
    CleaningReport, ComponentSize, DroppedComponents, EulerCharacteristic, FaceSizeCount,
    InputStatistics, Topology,
};

/// A cleaned triangle mesh: the largest connected component of the input, with maps back
/// to the input file's vertex and face indices.
#[derive(Debug, Clone)]
pub struct Mesh {
    /// Vertex positions in the input's units.
    pub positions: Vec<[f64; 3]>,
    /// Triangles as indices into `positions`, oriented as in the file.
    pub triangles: Vec<[u32; 3]>,
    /// For each vertex, its 0-based index in the input file.
    pub vertex_to_input: Vec<u32>,
    /// For each triangle, the 0-based index of the input face (polygon, or strip triangle)
    /// it came from.
    pub triangle_to_input: Vec<u32>,
    /// What cleaning found and did.
    pub report: CleaningReport,
}

/// A mesh as read, before cleaning: every input vertex (indices are the file's, 0-based),
/// polygons fan-triangulated, and for each triangle the input face it came from.
///
/// Parsers guarantee finite positions and in-range indices; [`clean`] checks again, so a
/// hand-built `RawMesh` cannot make it panic either.
#[derive(Debug, Clone, Default)]
pub struct RawMesh {
    /// The file it was read from (used in errors and the report).
    pub source: PathBuf,
    /// File format and, for PLY, its encoding.
    pub format: MeshFormat,
    /// All vertices of the file, in file order.
    pub positions: Vec<[f64; 3]>,
    /// Triangles over input vertex indices, oriented as in the file.
    pub triangles: Vec<[u32; 3]>,
    /// For each triangle, the 0-based input face index.
    pub triangle_to_input: Vec<u32>,
    /// Faces in the file: polygons, or (PLY triangle strips) non-degenerate strip triangles.
    pub input_faces: usize,
    /// How many input faces had each vertex count (strip triangles count as 3).
    pub face_sizes: Vec<FaceSizeCount>,
    /// Degenerate triangles inside PLY triangle strips (repeated index, used by strip
    /// encoders to join strips), skipped while decoding; not faces of the mesh.
    pub strip_degenerate_triangles_skipped: usize,
}

/// Mesh file formats this crate reads; PLY with its encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum MeshFormat {
    /// Object File Format (text).
    #[default]
    Off,
    /// Wavefront OBJ (text).
    Obj,
    /// PLY, ASCII encoding.
    PlyAscii,
    /// PLY, binary little-endian.
    PlyBinaryLittleEndian,
    /// PLY, binary big-endian.
    PlyBinaryBigEndian,
}

/// The file-level kind picked from an extension, before a PLY header tells the encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// `.ply`
    Ply,
    /// `.obj`
    Obj,
    /// `.off`
    Off,
}

impl FileKind {
    /// Picks the kind from the extension, case-insensitively.
    pub fn from_path(path: &Path) -> Result<FileKind, LoadError> {
        let extension = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match extension.as_str() {
            "ply" => Ok(FileKind::Ply),
            "obj" => Ok(FileKind::Obj),
            "off" => Ok(FileKind::Off),
            _ => Err(LoadError::UnknownExtension {
                path: path.to_owned(),
                extension,
            }),
        }
    }
}

impl std::fmt::Display for MeshFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            MeshFormat::Off => "OFF",
            MeshFormat::Obj => "OBJ",
            MeshFormat::PlyAscii => "PLY (ascii)",
            MeshFormat::PlyBinaryLittleEndian => "PLY (binary little endian)",
            MeshFormat::PlyBinaryBigEndian => "PLY (binary big endian)",
        })
    }
}

/// Loads and cleans one mesh file, picking the format from the extension (case-insensitive
/// `.ply`, `.obj`, `.off`). See [`clean`] for what cleaning does.
pub fn load_mesh(path: &Path) -> Result<Mesh, LoadError> {
    clean(read_mesh(path)?)
}

/// Reads one mesh file without cleaning: input vertex indices, polygons fan-triangulated,
/// `triangle_to_input` filled. Errors on malformed files, non-finite coordinates and
/// out-of-range indices.
pub fn read_mesh(path: &Path) -> Result<RawMesh, LoadError> {
    let kind = FileKind::from_path(path)?;
    let bytes = std::fs::read(path).map_err(|source| LoadError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_bytes(kind, &bytes, path)
}

/// Parses in-memory file contents of the given kind; `path` is only used in errors and
/// the report.
pub fn parse_bytes(kind: FileKind, bytes: &[u8], path: &Path) -> Result<RawMesh, LoadError> {
    let start = std::time::Instant::now();
    let raw = match kind {
        FileKind::Ply => parse_ply(bytes, path),
        FileKind::Obj => parse_obj(bytes, path),
        FileKind::Off => parse_off(bytes, path),
    }?;
    tracing::debug!(
        path = %path.display(),
        format = %raw.format,
        vertices = raw.positions.len(),
        faces = raw.input_faces,
        triangles = raw.triangles.len(),
        elapsed_ms = start.elapsed().as_secs_f64() * 1e3,
        "parsed mesh"
    );
    Ok(raw)
}

/// The folder of shared test meshes: `$DIFFSYM_DATA` if set (and then only if it exists),
/// else the first `a/../shared/data` that exists for `a` among the current directory and
/// its ancestors.
///
/// Tests and benches call this and skip, printing why, when it returns `None`: the meshes
/// are research data that are never copied into the repository.
pub fn shared_data_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("DIFFSYM_DATA") {
        let dir = PathBuf::from(dir);
        if dir.is_dir() {
            return Some(dir);
        }
        tracing::warn!(dir = %dir.display(), "DIFFSYM_DATA is set but is not a directory");
        return None;
    }
    let cwd = std::env::current_dir().ok()?;
    cwd.ancestors()
        .map(|a| a.join("..").join("shared").join("data"))
        .find(|candidate| candidate.is_dir())
        .map(|found| found.canonicalize().unwrap_or(found))
}

/// Collects faces while parsing: fan-triangulates polygons, numbers faces, and counts the
/// face sizes. Indices must already be validated by the parser.
#[derive(Debug, Default)]
pub(crate) struct FaceSink {
    pub(crate) triangles: Vec<[u32; 3]>,
    pub(crate) triangle_to_input: Vec<u32>,
    pub(crate) faces: usize,
    small_sizes: [usize; 16],
    large_sizes: BTreeMap<usize, usize>,
}

impl FaceSink {
    /// A sink with room for about `triangles` triangles.
    pub(crate) fn with_capacity(triangles: usize) -> Self {
        FaceSink {
            triangles: Vec::with_capacity(triangles),
            triangle_to_input: Vec::with_capacity(triangles),
            ..FaceSink::default()
        }
    }

    /// Adds one polygon of 3 or more vertices as a fan (v0, vk, vk+1): the orientation is
    /// the polygon's. Returns `false` when the face count no longer fits in `u32`.
    pub(crate) fn push_polygon(&mut self, polygon: &[u32]) -> bool {
        let Ok(face) = u32::try_from(self.faces) else {
            return false;
        };
        if let [first, rest @ ..] = polygon {
            for pair in rest.windows(2) {
                self.triangles.push([*first, pair[0], pair[1]]);
                self.triangle_to_input.push(face);
            }
        }
        self.count_size(polygon.len());
        true
    }

    /// Adds one triangle as its own face (a strip triangle).
    pub(crate) fn push_triangle(&mut self, triangle: [u32; 3]) -> bool {
        self.push_polygon(&triangle)
    }

    fn count_size(&mut self, size: usize) {
        self.faces += 1;
        match self.small_sizes.get_mut(size) {
            Some(count) => *count += 1,
            None => *self.large_sizes.entry(size).or_insert(0) += 1,
        }
    }

    /// The face-size histogram, by increasing size.
    pub(crate) fn face_sizes(&self) -> Vec<FaceSizeCount> {
        self.small_sizes
            .iter()
            .enumerate()
            .filter(|(_, count)| **count > 0)
            .map(|(vertices, &faces)| FaceSizeCount { vertices, faces })
            .chain(
                self.large_sizes
                    .iter()
                    .map(|(&vertices, &faces)| FaceSizeCount { vertices, faces }),
            )
            .collect()
    }
}

/// Largest vertex count that `u32` triangle indices can address.
pub(crate) const MAX_VERTICES: usize = u32::MAX as usize;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extension_picks_the_format_case_insensitively() {
        assert_eq!(
            FileKind::from_path(Path::new("a/b.OFF")).unwrap(),
            FileKind::Off
        );
        assert_eq!(
            FileKind::from_path(Path::new("b.Ply")).unwrap(),
            FileKind::Ply
        );
        assert_eq!(
            FileKind::from_path(Path::new("b.obj")).unwrap(),
            FileKind::Obj
        );
        let e = read_mesh(Path::new("dir/mesh.stl")).unwrap_err();
        match &e {
            LoadError::UnknownExtension { path, extension } => {
                assert_eq!(path, Path::new("dir/mesh.stl"));
                assert_eq!(extension, "stl");
            }
            other => panic!("{other}"),
        }
        assert!(
            e.to_string()
                .starts_with("dir/mesh.stl: unknown mesh extension"),
            "{e}"
        );
        let e = load_mesh(Path::new("no-extension")).unwrap_err();
        assert!(matches!(e, LoadError::UnknownExtension { .. }), "{e}");
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let path = Path::new("/nonexistent/diffsym/mesh.off");
        let e = load_mesh(path).unwrap_err();
        assert!(
            matches!(&e, LoadError::Io { path: p, .. } if p == path),
            "{e}"
        );
        assert!(
            e.to_string()
                .starts_with("/nonexistent/diffsym/mesh.off: cannot read"),
            "{e}"
        );
    }

    #[test]
    fn load_mesh_reads_and_cleans_a_file() {
        let dir = std::env::temp_dir().join(format!("diffsym-loader-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("square.OBJ");
        std::fs::write(
            &path,
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 5 5 5\nf 1 2 3 4\n",
        )
        .unwrap();
        let mesh = load_mesh(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(mesh.report.format, MeshFormat::Obj);
        assert_eq!(mesh.report.source, path);
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(mesh.vertex_to_input, vec![0, 1, 2, 3]);
        assert_eq!(mesh.triangle_to_input, vec![0, 0]);
        assert_eq!(mesh.report.unreferenced_vertices_dropped, 1);
        assert_eq!(mesh.report.boundary_loops, 1);
    }
}
