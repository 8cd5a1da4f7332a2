//! Wavefront OBJ reader, hand-rolled over bytes.
//!
//! Why not `tobj` (the design's choice): tobj 4.0.5 re-indexes every model's positions into
//! the order in which faces first reference them (`export_faces_multi_index` builds a
//! fresh position array per model; `single_index` does the same per vertex/texcoord/normal
//! triple). With any option set, the file's vertex indices are therefore lost, unreferenced
//! vertices vanish (stanford-bunny's 1,113 would go uncounted and `vertex_to_input` could
//! not map to the file), and its errors (`FaceParseError`, ...) carry no line number. The
//! subset needed here is small, so this module reads it directly:
//!
//! * `v x y z [w] [r g b]`: a vertex (only x y z are used);
//! * `f v1[/vt[/vn]] v2 ...`: a polygon, 1-based or negative (relative) position indices,
//!   texture/normal indices ignored; fan-triangulated (v1, vk, vk+1), keeping orientation;
//! * everything else (`vt`, `vn`, `o`, `g`, `s`, `usemtl`, `mtllib`, `l`, `p`, ...) and `#`
//!   comments are ignored. Objects and groups share one global vertex numbering in OBJ, so
//!   merging several objects into one mesh needs no offsets.
//!
//! Positive indices may refer forward (to vertices defined later, as some writers emit);
//! they are checked once the whole file is read. Negative indices are relative to the
//! vertices defined so far, as the format specifies.

use std::path::Path;

use crate::error::token_text;
use crate::text::{Lines, Tokens, parse_f64, parse_i64};
use crate::{EndOf, FaceSink, LoadError, Location, MAX_VERTICES, MeshFormat, RawMesh};

/// Parses the bytes of an OBJ file; `path` is used in errors and the report.
pub fn parse_obj(bytes: &[u8], path: &Path) -> Result<RawMesh, LoadError> {
    let mut positions: Vec<[f64; 3]> = Vec::new();
    // Faces as resolved 0-based indices (possibly out of range until the end), with their
    // line for errors.
    let mut corners: Vec<i64> = Vec::new();
    let mut face_starts: Vec<usize> = Vec::new();
    let mut face_lines: Vec<usize> = Vec::new();
    let mut ignored_lines = 0usize;

    for (line, text) in Lines::new(bytes) {
        let mut tokens = Tokens::new(text);
        let Some(keyword) = tokens.next() else {
            continue;
        };
        match keyword {
            b"v" => {
                let mut p = [0.0f64; 3];
                for (axis, slot) in p.iter_mut().enumerate() {
                    let token = tokens.next().ok_or_else(|| LoadError::UnexpectedEof {
                        path: path.to_owned(),
                        at: Location::Line(line),
                        what: EndOf::Line,
                        expected: format!("coordinate {} of a vertex", ["x", "y", "z"][axis]),
                    })?;
                    *slot = parse_f64(token).ok_or_else(|| LoadError::UnparsableNumber {
                        path: path.to_owned(),
                        at: Location::Line(line),
                        token: token_text(token),
                    })?;
                }
                if !p.iter().all(|c| c.is_finite()) {
                    return Err(LoadError::NonFiniteCoordinate {
                        path: path.to_owned(),
                        at: Location::Line(line),
                        vertex: positions.len(),
                    });
                }
                if positions.len() >= MAX_VERTICES {
                    return Err(LoadError::Malformed {
                        path: path.to_owned(),
                        at: Location::Line(line),
                        message: "more vertices than 32-bit indices can address".into(),
                    });
                }
                positions.push(p);
            }
            b"f" => {
                let face = face_starts.len();
                face_starts.push(corners.len());
                face_lines.push(line);
                let mut count = 0usize;
                for token in tokens {
                    let position = token.split(|&b| b == b'/').next().unwrap_or_default();
                    let value = parse_i64(position).ok_or_else(|| LoadError::UnparsableNumber {
                        path: path.to_owned(),
                        at: Location::Line(line),
                        token: token_text(token),
                    })?;
                    let index = match value {
                        0 => {
                            return Err(LoadError::IndexOutOfRange {
                                path: path.to_owned(),
                                at: Location::Line(line),
                                face,
                                index: -1,
                                vertex_count: positions.len(),
                            });
                        }
                        v if v > 0 => v - 1,
                        v => positions.len() as i64 + v,
                    };
                    corners.push(index);
                    count += 1;
                }
                if count < 3 {
                    return Err(LoadError::FaceTooSmall {
                        path: path.to_owned(),
                        at: Location::Line(line),
                        face,
                        vertices: count,
                    });
                }
            }
            _ => ignored_lines += 1,
        }
    }
    if ignored_lines > 0 {
        tracing::debug!(path = %path.display(), ignored_lines, "OBJ lines other than v/f ignored");
    }

    // Resolve and triangulate now that every vertex is known.
    let vertex_count = positions.len();
    let mut sink = FaceSink::with_capacity(corners.len().saturating_sub(2 * face_starts.len()));
    let mut polygon: Vec<u32> = Vec::with_capacity(8);
    for (face, &start) in face_starts.iter().enumerate() {
        let end = face_starts.get(face + 1).copied().unwrap_or(corners.len());
        let line = face_lines.get(face).copied().unwrap_or(0);
        polygon.clear();
        for &index in corners.get(start..end).unwrap_or_default() {
            match u32::try_from(index) {
                Ok(i) if (i as usize) < vertex_count => polygon.push(i),
                _ => {
                    return Err(LoadError::IndexOutOfRange {
                        path: path.to_owned(),
                        at: Location::Line(line),
                        face,
                        index,
                        vertex_count,
                    });
                }
            }
        }
        if !sink.push_polygon(&polygon) {
            return Err(crate::off::too_many_faces(path, line));
        }
    }

    Ok(RawMesh {
        source: path.to_owned(),
        format: MeshFormat::Obj,
        positions,
        face_sizes: sink.face_sizes(),
        input_faces: sink.faces,
        triangles: sink.triangles,
        triangle_to_input: sink.triangle_to_input,
        strip_degenerate_triangles_skipped: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<RawMesh, LoadError> {
        parse_obj(text.as_bytes(), Path::new("test.obj"))
    }

    #[test]
    fn quads_negative_indices_and_objects() {
        let text = "# cube corner\nmtllib x.mtl\no first\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\n\
                    vt 0 0\nvn 0 0 1\ns off\nf 1/1/1 2/1/1 3/1/1 4/1/1\n\
                    o second\nv 0 0 1 0.5 0.5 0.5\nv 1 0 1\nv 0.5 0.5 2\n\
                    usemtl m\nf -3//1 -2//1 -1//1\ng part\nf 5 6 2 1 7\nl 1 2\n";
        let m = parse(text).unwrap();
        assert_eq!(m.format, MeshFormat::Obj);
        assert_eq!(m.positions.len(), 7);
        assert_eq!(m.positions[4], [0.0, 0.0, 1.0]);
        assert_eq!(
            m.triangles,
            vec![
                [0, 1, 2],
                [0, 2, 3],
                [4, 5, 6],
                [4, 5, 1],
                [4, 1, 0],
                [4, 0, 6]
            ]
        );
        assert_eq!(m.triangle_to_input, vec![0, 0, 1, 2, 2, 2]);
        assert_eq!(m.input_faces, 3);
        let sizes: Vec<(usize, usize)> =
            m.face_sizes.iter().map(|s| (s.vertices, s.faces)).collect();
        assert_eq!(sizes, vec![(3, 1), (4, 1), (5, 1)]);
    }

    #[test]
    fn forward_references_resolve() {
        let m = parse("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::IndexOutOfRange {
                    at: Location::Line(4),
                    face: 0,
                    index: 3,
                    vertex_count: 3,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 1 2\n").unwrap_err();
        assert!(
            matches!(e, LoadError::IndexOutOfRange { index: -1, .. }),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::IndexOutOfRange {
                    at: Location::Line(4),
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 1 0 0\n\nf 1 2\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::FaceTooSmall {
                    at: Location::Line(4),
                    vertices: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 1 0 x\n").unwrap_err();
        assert!(
            matches!(&e, LoadError::UnparsableNumber { at: Location::Line(2), token, .. } if token == "x"),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 1 0\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::UnexpectedEof {
                    at: Location::Line(2),
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 1 NaN 0\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::NonFiniteCoordinate {
                    at: Location::Line(2),
                    vertex: 1,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("v 0 0 0\nf 1 a 1\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::UnparsableNumber {
                    at: Location::Line(2),
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().starts_with("test.obj: line 2: "), "{e}");
    }
}
