//! Readers of the symmetry ground truth shipped with the research meshes (DESIGN.md §5):
//! TOSCA `<class>.sym` (line i: the 1-based index of the vertex symmetric to vertex i) and
//! SHREC'16 `kidXX_sym.txt` (kid00: one index a line like TOSCA; the others two columns
//! `vertex symmetric`, 0 meaning no partner; 1-based).
//!
//! Both map *input* vertex indices; [`SymmetryGroundTruth::on_cleaned`] carries the map over
//! to the cleaned mesh through its `vertex_to_input`.

use std::path::{Path, PathBuf};

use crate::Mesh;

/// Why a ground-truth file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum GroundTruthError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line does not hold the expected indices.
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        message: String,
    },
}

/// A self-map of a mesh's input vertices: for each input vertex (0-based), its symmetric
/// partner (0-based), or `None` where the file gives none.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SymmetryGroundTruth {
    /// Partner of every input vertex the file covers, by input index.
    pub partner: Vec<Option<u32>>,
}

impl SymmetryGroundTruth {
    /// Where the shared data keeps the symmetry file of `mesh` (a path relative to `data`):
    /// `tosca/<class>.sym` for `tosca/<class><n>.off`, `shrec16/kidXX_sym.txt` for
    /// `shrec16/kidXX.off`.
    pub fn path_for(data: &Path, mesh: &str) -> PathBuf {
        let stem = Path::new(mesh)
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        if mesh.starts_with("tosca/") {
            let class = stem.trim_end_matches(|c: char| c.is_ascii_digit());
            data.join("tosca").join(format!("{class}.sym"))
        } else {
            data.join("shrec16").join(format!("{stem}_sym.txt"))
        }
    }

    /// Reads either format, telling them apart by the number of columns: one index a line
    /// (TOSCA, SHREC'16 kid00) or `vertex symmetric` pairs (the other SHREC'16 kids).
    pub fn read(path: &Path) -> Result<Self, GroundTruthError> {
        let text = std::fs::read_to_string(path).map_err(|source| GroundTruthError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses file contents; `path` is used in errors only.
    pub fn parse(text: &str, path: &Path) -> Result<Self, GroundTruthError> {
        let mut partner: Vec<Option<u32>> = Vec::new();
        for (number, line) in text.lines().enumerate() {
            let fail = |message: String| GroundTruthError::Parse {
                path: path.to_owned(),
                line: number + 1,
                message,
            };
            let fields: Result<Vec<u64>, _> =
                line.split_whitespace().map(str::parse::<u64>).collect();
            let fields = fields.map_err(|e| fail(format!("not an index: {e}")))?;
            let to_index = |one_based: u64| -> Result<Option<u32>, GroundTruthError> {
                match one_based {
                    0 => Ok(None),
                    k => u32::try_from(k - 1)
                        .map(Some)
                        .map_err(|_| fail(format!("index {k} out of range"))),
                }
            };
            match fields.as_slice() {
                [] => continue,
                [symmetric] => partner.push(to_index(*symmetric)?),
                [vertex, symmetric] => {
                    let Some(vertex) = to_index(*vertex)? else {
                        return Err(fail("vertex index 0 in a 1-based file".into()));
                    };
                    let vertex = vertex as usize;
                    if partner.len() <= vertex {
                        partner.resize(vertex + 1, None);
                    }
                    partner[vertex] = to_index(*symmetric)?;
                }
                _ => {
                    return Err(fail(format!(
                        "expected 1 or 2 indices, found {}",
                        fields.len()
                    )));
                }
            }
        }
        Ok(Self { partner })
    }

    /// The map on the cleaned mesh: for each cleaned vertex, the cleaned index of its partner,
    /// or `None` when the file gives none or cleaning dropped the partner.
    pub fn on_cleaned(&self, mesh: &Mesh) -> Vec<Option<u32>> {
        let input_count = mesh
            .vertex_to_input
            .iter()
            .map(|&i| i as usize + 1)
            .max()
            .unwrap_or(0)
            .max(self.partner.len());
        let mut input_to_cleaned = vec![None; input_count];
        for (cleaned, &input) in mesh.vertex_to_input.iter().enumerate() {
            input_to_cleaned[input as usize] = Some(cleaned as u32);
        }
        mesh.vertex_to_input
            .iter()
            .map(|&input| {
                let p = (*self.partner.get(input as usize)?)?;
                *input_to_cleaned.get(p as usize)?
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetry_files_are_found_by_class_and_by_kid() {
        let data = Path::new("data");
        assert_eq!(
            SymmetryGroundTruth::path_for(data, "tosca/centaur2.off"),
            data.join("tosca").join("centaur.sym")
        );
        assert_eq!(
            SymmetryGroundTruth::path_for(data, "shrec16/kid07.off"),
            data.join("shrec16").join("kid07_sym.txt")
        );
    }

    #[test]
    fn one_column_and_two_column_files_read_alike() {
        let one = SymmetryGroundTruth::parse("3\n2\n1\n", Path::new("a.sym")).unwrap();
        assert_eq!(one.partner, vec![Some(2), Some(1), Some(0)]);
        let two =
            SymmetryGroundTruth::parse("  1   3 \n  2   0 \n  3   1 \n", Path::new("kid_sym.txt"))
                .unwrap();
        assert_eq!(two.partner, vec![Some(2), None, Some(0)]);
    }

    #[test]
    fn bad_lines_name_the_file_and_line() {
        let e = SymmetryGroundTruth::parse("1\nx\n", Path::new("b.sym")).unwrap_err();
        assert!(e.to_string().starts_with("b.sym:2: not an index"), "{e}");
        let e = SymmetryGroundTruth::parse("1 2 3\n", Path::new("c.sym")).unwrap_err();
        assert!(e.to_string().starts_with("c.sym:1: expected 1 or 2"), "{e}");
    }
}
