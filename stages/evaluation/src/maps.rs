//! Readers of the maps being scored and of plain ground-truth maps: the SHREC'16
//! correspondence format (`best.corr`: per input vertex `face u v w`, the face 1-based into
//! the input file's face list, u v w the weights of its corners in file order) and plain
//! vertex maps (one image index per input vertex a line, 0- or 1-based).
//!
//! Blank lines may end a file; anywhere else they are an error, since every line stands for
//! the vertex of its number.

use std::path::Path;

use diffsym_loader::ground_truth::SymmetryGroundTruth;

use crate::EvaluationError;

/// How the indices in a plain vertex map count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum IndexBase {
    /// 0-based; `-1` means "no image".
    Zero,
    /// 1-based; `0` means "no image" (as in the SHREC'16 ground truth).
    One,
}

/// A point on the input mesh: a 0-based input face and the barycentric weights of its three
/// corners in file order (non-negative, summing to 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputSurfacePoint {
    /// 0-based index into the input file's face list.
    pub face: u32,
    /// Weights of the face's corners, in the order the file lists them.
    pub barycentric: [f64; 3],
}

/// A predicted self-map of a mesh's input vertices.
#[derive(Debug, Clone, PartialEq)]
pub enum PredictedMap {
    /// Each input vertex's image vertex (0-based input index), or `None` where the map gives
    /// none.
    Vertices(Vec<Option<u32>>),
    /// Each input vertex's image as a point on an input face, or `None` where the map gives
    /// none.
    SurfacePoints(Vec<Option<InputSurfacePoint>>),
}

impl PredictedMap {
    /// Input vertices the map covers.
    pub fn len(&self) -> usize {
        match self {
            PredictedMap::Vertices(images) => images.len(),
            PredictedMap::SurfacePoints(points) => points.len(),
        }
    }

    /// True when the map covers no vertex.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// How far below zero a barycentric weight may be (rounding in the file) before the line is
/// rejected; such weights are read as 0 and the rest renormalised.
pub const NEGATIVE_WEIGHT_TOLERANCE: f64 = 1e-6;

fn read_text(path: &Path) -> Result<String, EvaluationError> {
    std::fs::read_to_string(path).map_err(|source| EvaluationError::Io {
        path: path.to_owned(),
        source,
    })
}

/// The lines that stand for vertices, numbered from 1: trailing blank lines dropped, a blank
/// line before the end an error.
fn vertex_lines<'a>(text: &'a str, path: &Path) -> Result<Vec<(usize, &'a str)>, EvaluationError> {
    let lines: Vec<&str> = text.lines().collect();
    let end = lines
        .iter()
        .rposition(|line| !line.trim().is_empty())
        .map_or(0, |last| last + 1);
    lines[..end]
        .iter()
        .enumerate()
        .map(|(index, line)| {
            if line.trim().is_empty() {
                Err(EvaluationError::Parse {
                    path: path.to_owned(),
                    line: index + 1,
                    message: "blank line inside a per-vertex map".into(),
                })
            } else {
                Ok((index + 1, *line))
            }
        })
        .collect()
}

fn check_line_count(
    lines: usize,
    input_vertices: usize,
    path: &Path,
) -> Result<(), EvaluationError> {
    if lines == input_vertices {
        Ok(())
    } else {
        Err(EvaluationError::LineCount {
            path: path.to_owned(),
            expected: input_vertices,
            found: lines,
        })
    }
}

/// Parses a SHREC'16 correspondence file for a mesh of `input_vertices` vertices and
/// `input_faces` faces; `path` is used in errors only. The line `0 0 0 0` (face 0, which
/// the 1-based format otherwise never uses) means "no image": `diffsym run` writes it for
/// vertices that cleaning dropped.
pub fn parse_corr(
    text: &str,
    path: &Path,
    input_vertices: usize,
    input_faces: usize,
) -> Result<Vec<Option<InputSurfacePoint>>, EvaluationError> {
    let lines = vertex_lines(text, path)?;
    check_line_count(lines.len(), input_vertices, path)?;
    lines
        .into_iter()
        .map(|(line, content)| {
            let fail = |message: String| EvaluationError::Parse {
                path: path.to_owned(),
                line,
                message,
            };
            let fields: Vec<&str> = content.split_whitespace().collect();
            let [face, u, v, w] = fields.as_slice() else {
                return Err(fail(format!(
                    "expected `face u v w`, found {} fields",
                    fields.len()
                )));
            };
            let face: u64 = face
                .parse()
                .map_err(|e| fail(format!("face {face:?} is not an index: {e}")))?;
            if face == 0 && [u, v, w].iter().all(|x| x.parse::<f64>() == Ok(0.0)) {
                return Ok(None);
            }
            if face == 0 || face > input_faces as u64 {
                return Err(fail(format!(
                    "face {face} out of range 1..={input_faces} (1-based)"
                )));
            }
            let mut barycentric = [0.0; 3];
            for (weight, field) in barycentric.iter_mut().zip([u, v, w]) {
                let value: f64 = field
                    .parse()
                    .map_err(|e| fail(format!("weight {field:?} is not a number: {e}")))?;
                if !value.is_finite() || value < -NEGATIVE_WEIGHT_TOLERANCE {
                    return Err(fail(format!(
                        "weight {value} is not a barycentric weight (finite, >= 0)"
                    )));
                }
                *weight = value.max(0.0);
            }
            let sum: f64 = barycentric.iter().sum();
            if sum <= 0.0 {
                return Err(fail("weights sum to 0".into()));
            }
            Ok(Some(InputSurfacePoint {
                face: (face - 1) as u32,
                barycentric: barycentric.map(|b| b / sum),
            }))
        })
        .collect()
}

/// Reads a SHREC'16 correspondence file (see [`parse_corr`]).
pub fn read_corr(
    path: &Path,
    input_vertices: usize,
    input_faces: usize,
) -> Result<Vec<Option<InputSurfacePoint>>, EvaluationError> {
    parse_corr(&read_text(path)?, path, input_vertices, input_faces)
}

/// Parses a plain vertex map, one index a line, checking every index against
/// `input_vertices`; `path` is used in errors only. Returns the 0-based image of each line.
fn parse_indices(
    text: &str,
    path: &Path,
    base: IndexBase,
    input_vertices: usize,
) -> Result<Vec<Option<u32>>, EvaluationError> {
    vertex_lines(text, path)?
        .into_iter()
        .map(|(line, content)| {
            let fail = |message: String| EvaluationError::Parse {
                path: path.to_owned(),
                line,
                message,
            };
            let fields: Vec<&str> = content.split_whitespace().collect();
            let [field] = fields.as_slice() else {
                return Err(fail(format!(
                    "expected one index, found {} fields",
                    fields.len()
                )));
            };
            let value: i64 = field
                .parse()
                .map_err(|e| fail(format!("{field:?} is not an index: {e}")))?;
            let image = match (base, value) {
                (IndexBase::Zero, -1) | (IndexBase::One, 0) => return Ok(None),
                (IndexBase::Zero, k) => k,
                (IndexBase::One, k) => k - 1,
            };
            if image < 0 || image >= input_vertices as i64 {
                let shown = match base {
                    IndexBase::Zero => "0-based, -1 for none",
                    IndexBase::One => "1-based, 0 for none",
                };
                return Err(fail(format!(
                    "index {value} out of range for {input_vertices} vertices ({shown})"
                )));
            }
            Ok(Some(image as u32))
        })
        .collect()
}

/// Parses a plain predicted vertex map: exactly one line per input vertex.
pub fn parse_vertex_map(
    text: &str,
    path: &Path,
    base: IndexBase,
    input_vertices: usize,
) -> Result<Vec<Option<u32>>, EvaluationError> {
    let images = parse_indices(text, path, base, input_vertices)?;
    check_line_count(images.len(), input_vertices, path)?;
    Ok(images)
}

/// Reads a plain predicted vertex map (see [`parse_vertex_map`]).
pub fn read_vertex_map(
    path: &Path,
    base: IndexBase,
    input_vertices: usize,
) -> Result<Vec<Option<u32>>, EvaluationError> {
    parse_vertex_map(&read_text(path)?, path, base, input_vertices)
}

/// Reads a symmetry ground truth for a mesh of `input_vertices` vertices: 1-based files
/// through [`SymmetryGroundTruth::read`] (TOSCA `.sym`, both SHREC'16 layouts, plain 1-based
/// maps), 0-based ones as a plain vertex map. Vertices past the file's end have no partner;
/// a file covering more vertices than the mesh has is an error. `mesh` names the mesh in the
/// error when the file does not exist.
pub fn read_truth(
    path: &Path,
    base: IndexBase,
    input_vertices: usize,
    mesh: &Path,
) -> Result<Vec<Option<u32>>, EvaluationError> {
    if !path.is_file() {
        return Err(EvaluationError::MissingGroundTruth {
            path: path.to_owned(),
            mesh: mesh.to_owned(),
        });
    }
    let mut partner = match base {
        IndexBase::One => SymmetryGroundTruth::read(path)?.partner,
        IndexBase::Zero => parse_indices(&read_text(path)?, path, base, input_vertices)?,
    };
    if partner.len() > input_vertices {
        return Err(EvaluationError::TruthLength {
            path: path.to_owned(),
            expected: input_vertices,
            found: partner.len(),
        });
    }
    if let Some(line) = partner
        .iter()
        .position(|p| p.is_some_and(|p| p as usize >= input_vertices))
    {
        return Err(EvaluationError::Parse {
            path: path.to_owned(),
            line: line + 1,
            message: format!("partner out of range for {input_vertices} vertices"),
        });
    }
    partner.resize(input_vertices, None);
    Ok(partner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corr_lines_become_zero_based_faces_with_normalised_weights() {
        let points: Vec<InputSurfacePoint> = parse_corr(
            "1 1 0 0\n3 0.25 0.25 0.5\n2 0.2 0.2 0.2\n\n",
            Path::new("a.corr"),
            3,
            3,
        )
        .unwrap()
        .into_iter()
        .flatten()
        .collect();
        assert_eq!(points.len(), 3);
        assert_eq!(points[0].face, 0);
        assert_eq!(points[0].barycentric, [1.0, 0.0, 0.0]);
        assert_eq!(points[1].face, 2);
        assert_eq!(points[1].barycentric, [0.25, 0.25, 0.5]);
        for b in points[2].barycentric {
            assert!((b - 1.0 / 3.0).abs() < 1e-15, "{b}");
        }
    }

    #[test]
    fn a_corr_line_of_zeros_is_a_vertex_without_image() {
        let points = parse_corr("0 0 0 0\n1 1 0 0\n", Path::new("a.corr"), 2, 3).unwrap();
        assert_eq!(points[0], None);
        assert_eq!(points[1].map(|p| p.face), Some(0));
    }

    #[test]
    fn corr_errors_name_the_file_and_line() {
        let cases = [
            ("1 1 0 0\n4 1 0 0\n", "a.corr:2: face 4 out of range"),
            ("1 1 0 0\n0 1 0 0\n", "a.corr:2: face 0 out of range"),
            ("1 1 0 0\n0 0 0 1\n", "a.corr:2: face 0 out of range"),
            (
                "1 1 0 0\n1 x 0 0\n",
                "a.corr:2: weight \"x\" is not a number",
            ),
            (
                "1 1 0 0\n1 1 0\n",
                "a.corr:2: expected `face u v w`, found 3",
            ),
            ("1 -0.5 1 0\n1 1 0 0\n", "a.corr:1: weight -0.5 is not"),
            ("1 NaN 1 0\n1 1 0 0\n", "a.corr:1: weight NaN is not"),
            ("1 0 0 0\n1 1 0 0\n", "a.corr:1: weights sum to 0"),
            ("\n1 1 0 0\n", "a.corr:1: blank line"),
            ("1 1 0 0\n", "a.corr: 1 map lines for a mesh of 2"),
        ];
        for (text, expected) in cases {
            let e = parse_corr(text, Path::new("a.corr"), 2, 3).unwrap_err();
            assert!(e.to_string().starts_with(expected), "{text:?}: {e}");
        }
    }

    #[test]
    fn vertex_maps_read_in_either_base_with_a_no_image_marker() {
        let zero = parse_vertex_map("2\n-1\n0\n", Path::new("m.txt"), IndexBase::Zero, 3);
        assert_eq!(zero.unwrap(), vec![Some(2), None, Some(0)]);
        let one = parse_vertex_map("3\n0\n1\n", Path::new("m.txt"), IndexBase::One, 3);
        assert_eq!(one.unwrap(), vec![Some(2), None, Some(0)]);
    }

    #[test]
    fn vertex_map_errors_name_the_file_and_line() {
        let cases = [
            (
                "0\n3\n1\n",
                IndexBase::Zero,
                "m.txt:2: index 3 out of range",
            ),
            ("1\n4\n1\n", IndexBase::One, "m.txt:2: index 4 out of range"),
            (
                "1\n-1\n1\n",
                IndexBase::One,
                "m.txt:2: index -1 out of range",
            ),
            (
                "0\n1.5\n1\n",
                IndexBase::Zero,
                "m.txt:2: \"1.5\" is not an index",
            ),
            (
                "0\n1 2\n1\n",
                IndexBase::Zero,
                "m.txt:2: expected one index",
            ),
            (
                "0\n1\n",
                IndexBase::Zero,
                "m.txt: 2 map lines for a mesh of 3",
            ),
        ];
        for (text, base, expected) in cases {
            let e = parse_vertex_map(text, Path::new("m.txt"), base, 3).unwrap_err();
            assert!(e.to_string().starts_with(expected), "{text:?}: {e}");
        }
    }

    #[test]
    fn truth_files_are_checked_against_the_mesh_and_padded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.sym");
        std::fs::write(&path, "2\n1\n").unwrap();
        let truth = read_truth(&path, IndexBase::One, 3, Path::new("m.off")).unwrap();
        assert_eq!(truth, vec![Some(1), Some(0), None]);
        let e = read_truth(&path, IndexBase::One, 1, Path::new("m.off")).unwrap_err();
        assert!(
            e.to_string()
                .ends_with("t.sym: covers 2 vertices, the mesh has 1"),
            "{e}"
        );
        std::fs::write(&path, "1\n0\n-1\n").unwrap();
        let truth = read_truth(&path, IndexBase::Zero, 3, Path::new("m.off")).unwrap();
        assert_eq!(truth, vec![Some(1), Some(0), None]);
        std::fs::write(&path, "1\n5\n").unwrap();
        let e = read_truth(&path, IndexBase::One, 3, Path::new("m.off")).unwrap_err();
        assert!(
            e.to_string()
                .ends_with("t.sym:2: partner out of range for 3 vertices"),
            "{e}"
        );
        let missing = dir.path().join("none.sym");
        let e = read_truth(&missing, IndexBase::One, 3, Path::new("m.off")).unwrap_err();
        assert!(
            matches!(e, EvaluationError::MissingGroundTruth { .. }),
            "{e}"
        );
    }
}
