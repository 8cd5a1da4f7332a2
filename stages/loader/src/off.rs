//! OFF reader, hand-rolled over bytes: the one OFF crate found caps meshes at 10k
//! vertices, and the TOSCA files (3.6 MB, 52k vertices) must parse in well under 100 ms.
//!
//! Accepted: a signature `[ST][C][N][n]OFF` (e.g. `OFF`, `COFF`, `NOFF`, `CNOFF`, `STOFF`;
//! `nOFF` only with dimension 3), or no signature at all (the file starts with the counts);
//! the counts `V F [E]` on the signature line or the next line; `#` comments anywhere, to
//! the end of the line; blank lines. Each vertex is one line whose first three numbers
//! are x y z (extra values — normals, colours, texture coordinates — are ignored); each
//! face is one line `n i1 .. in` (0-based) with optional trailing colour values ignored.
//! Polygons are fan-triangulated. Not accepted (clear error): `4OFF` and `OFF BINARY`.

use std::path::Path;

use crate::error::token_text;
use crate::text::{Lines, Tokens, parse_f64, parse_i64};
use crate::{EndOf, FaceSink, LoadError, Location, MAX_VERTICES, MeshFormat, RawMesh};

/// Parses the bytes of an OFF file; `path` is used in errors and the report.
pub fn parse_off(bytes: &[u8], path: &Path) -> Result<RawMesh, LoadError> {
    let mut lines = Lines::new(bytes);
    let header_error = |line: usize, message: String| LoadError::MalformedHeader {
        path: path.to_owned(),
        at: Location::Line(line),
        message,
    };

    // Signature (optional) and counts.
    let Some((first_line, mut tokens)) = lines.next_nonempty() else {
        return Err(LoadError::UnexpectedEof {
            path: path.to_owned(),
            at: Location::Line(lines.line().max(1)),
            what: EndOf::File,
            expected: "an OFF header".into(),
        });
    };
    let first = tokens.peek().unwrap_or_default();
    let (count_line, mut count_tokens) = if parse_i64(first).is_some() {
        tracing::debug!(path = %path.display(), "OFF without signature: counts on line 1");
        (first_line, tokens)
    } else {
        tokens.next();
        check_signature(first, &mut tokens).map_err(|m| header_error(first_line, m))?;
        if tokens.peek().is_some() {
            (first_line, tokens)
        } else {
            match lines.next_nonempty() {
                Some(next) => next,
                None => {
                    return Err(LoadError::UnexpectedEof {
                        path: path.to_owned(),
                        at: Location::Line(lines.line() + 1),
                        what: EndOf::File,
                        expected: "the vertex and face counts".into(),
                    });
                }
            }
        }
    };
    let mut count = |what: &str| -> Result<u64, LoadError> {
        let token = count_tokens
            .next()
            .ok_or_else(|| LoadError::UnexpectedEof {
                path: path.to_owned(),
                at: Location::Line(count_line),
                what: EndOf::Line,
                expected: format!("the {what} count"),
            })?;
        let value = parse_i64(token).ok_or_else(|| LoadError::UnparsableNumber {
            path: path.to_owned(),
            at: Location::Line(count_line),
            token: token_text(token),
        })?;
        u64::try_from(value)
            .map_err(|_| header_error(count_line, format!("negative {what} count {value}")))
    };
    let vertex_count = count("vertex")?;
    let face_count = count("face")?;
    // The edge count, when present, is ignored (it is often 0 or wrong).

    // Each vertex and face takes at least one byte: refuse counts the file cannot hold
    // before reserving anything.
    let remaining = lines.remaining();
    for (what, n) in [("vertices", vertex_count), ("faces", face_count)] {
        if n > remaining as u64 {
            return Err(LoadError::CountExceedsFile {
                path: path.to_owned(),
                at: Location::Line(count_line),
                element: what.into(),
                count: n,
                bytes: remaining,
            });
        }
    }
    // Both now fit in usize (they are at most the file length).
    let vertex_count = vertex_count as usize;
    let face_count = face_count as usize;
    if vertex_count > MAX_VERTICES {
        return Err(header_error(
            count_line,
            format!("{vertex_count} vertices exceed 32-bit indices"),
        ));
    }

    // A vertex line has at least 6 bytes ("0 0 0\n"), a face line at least 8.
    let mut positions = Vec::with_capacity(vertex_count.min(remaining / 6));
    for v in 0..vertex_count {
        let Some((line, mut tokens)) = lines.next_nonempty() else {
            return Err(eof(path, &lines, format!("vertex {v} of {vertex_count}")));
        };
        let mut p = [0.0f64; 3];
        for (axis, slot) in p.iter_mut().enumerate() {
            let token = tokens.next().ok_or_else(|| LoadError::UnexpectedEof {
                path: path.to_owned(),
                at: Location::Line(line),
                what: EndOf::Line,
                expected: format!("coordinate {} of vertex {v}", ["x", "y", "z"][axis]),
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
                vertex: v,
            });
        }
        positions.push(p);
    }

    let mut sink = FaceSink::with_capacity(face_count.min(remaining / 8));
    let mut polygon: Vec<u32> = Vec::with_capacity(8);
    for f in 0..face_count {
        let Some((line, mut tokens)) = lines.next_nonempty() else {
            return Err(eof(path, &lines, format!("face {f} of {face_count}")));
        };
        let n = next_int(&mut tokens, path, line, || {
            format!("vertex count of face {f}")
        })?;
        if n < 3 {
            return Err(LoadError::FaceTooSmall {
                path: path.to_owned(),
                at: Location::Line(line),
                face: f,
                vertices: usize::try_from(n.max(0)).unwrap_or(0),
            });
        }
        polygon.clear();
        for k in 0..n {
            let index = next_int(&mut tokens, path, line, || {
                format!("index {k} of the {n} of face {f}")
            })?;
            match u32::try_from(index) {
                Ok(i) if (i as usize) < vertex_count => polygon.push(i),
                _ => {
                    return Err(LoadError::IndexOutOfRange {
                        path: path.to_owned(),
                        at: Location::Line(line),
                        face: f,
                        index,
                        vertex_count,
                    });
                }
            }
        }
        if !sink.push_polygon(&polygon) {
            return Err(too_many_faces(path, line));
        }
    }

    Ok(RawMesh {
        source: path.to_owned(),
        format: MeshFormat::Off,
        positions,
        face_sizes: sink.face_sizes(),
        input_faces: sink.faces,
        triangles: sink.triangles,
        triangle_to_input: sink.triangle_to_input,
        strip_degenerate_triangles_skipped: 0,
    })
}

/// Checks an OFF signature `[ST][C][N][4][n]OFF`; for `nOFF` consumes the dimension.
fn check_signature(signature: &[u8], tokens: &mut Tokens<'_>) -> Result<(), String> {
    let shown = || token_text(signature);
    let Some(mut prefix) = signature.strip_suffix(b"OFF") else {
        return Err(format!(
            "expected an OFF signature such as OFF, COFF, NOFF, found {:?}",
            shown()
        ));
    };
    for part in [&b"ST"[..], b"C", b"N"] {
        if let Some(rest) = prefix.strip_prefix(part) {
            prefix = rest;
        }
    }
    if prefix.starts_with(b"4") {
        return Err(format!("{:?}: 4-dimensional OFF is not supported", shown()));
    }
    if let Some(rest) = prefix.strip_prefix(b"n") {
        prefix = rest;
        let dimension = tokens.next().and_then(parse_i64);
        if dimension != Some(3) {
            return Err(format!(
                "{:?}: only dimension 3 is supported, found {dimension:?}",
                shown()
            ));
        }
    }
    if !prefix.is_empty() {
        return Err(format!("unknown OFF signature {:?}", shown()));
    }
    if tokens.peek() == Some(b"BINARY") {
        return Err("binary OFF is not supported".into());
    }
    Ok(())
}

fn next_int(
    tokens: &mut Tokens<'_>,
    path: &Path,
    line: usize,
    what: impl FnOnce() -> String,
) -> Result<i64, LoadError> {
    let Some(token) = tokens.next() else {
        return Err(LoadError::UnexpectedEof {
            path: path.to_owned(),
            at: Location::Line(line),
            what: EndOf::Line,
            expected: what(),
        });
    };
    parse_i64(token).ok_or_else(|| LoadError::UnparsableNumber {
        path: path.to_owned(),
        at: Location::Line(line),
        token: token_text(token),
    })
}

fn eof(path: &Path, lines: &Lines<'_>, expected: String) -> LoadError {
    LoadError::UnexpectedEof {
        path: path.to_owned(),
        at: Location::Line(lines.line() + 1),
        what: EndOf::File,
        expected,
    }
}

pub(crate) fn too_many_faces(path: &Path, line: usize) -> LoadError {
    LoadError::Malformed {
        path: path.to_owned(),
        at: Location::Line(line),
        message: "more faces than 32-bit face indices can number".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<RawMesh, LoadError> {
        parse_off(text.as_bytes(), Path::new("test.off"))
    }

    #[test]
    fn plain_triangles() {
        let m = parse("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n").unwrap();
        assert_eq!(m.format, MeshFormat::Off);
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.positions[3], [1.0, 1.0, 0.0]);
        assert_eq!(m.triangles, vec![[0, 1, 2], [1, 3, 2]]);
        assert_eq!(m.triangle_to_input, vec![0, 1]);
        assert_eq!(m.input_faces, 2);
    }

    #[test]
    fn comments_blank_lines_coff_same_line_counts_and_polygons() {
        let text = "# leading comment\n\nCOFF 5 2 7 # counts on the signature line\n\
                    0 0 0 255 0 0 255\n\n1 0 0 0 255 0 255 # a comment\n# between\n\
                    1 1 0 0 0 255 255\n0 1 0 1 1 1 1\n0.5 0.5 1e0 9 9 9 9\n\
                    4 0 1 2 3 0.1 0.2 0.3\n  3  3 2 4\n";
        let m = parse(text).unwrap();
        assert_eq!(m.positions.len(), 5);
        assert_eq!(m.positions[4], [0.5, 0.5, 1.0]);
        // quad fan (0,1,2),(0,2,3), then the triangle; colour values ignored
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [3, 2, 4]]);
        assert_eq!(m.triangle_to_input, vec![0, 0, 1]);
        assert_eq!(m.input_faces, 2);
        let sizes: Vec<(usize, usize)> =
            m.face_sizes.iter().map(|s| (s.vertices, s.faces)).collect();
        assert_eq!(sizes, vec![(3, 1), (4, 1)]);
    }

    #[test]
    fn signatures_and_headerless() {
        for sig in ["NOFF", "CNOFF", "STOFF", "STCNOFF", "nOFF 3"] {
            let text = format!("{sig}\n3 1\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n");
            let m = parse(&text).unwrap_or_else(|e| panic!("{sig}: {e}"));
            assert_eq!(m.triangles, vec![[0, 1, 2]], "{sig}");
        }
        let m = parse("3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 2 1 0\n").unwrap();
        assert_eq!(m.triangles, vec![[2, 1, 0]]);
        for bad in [
            "4OFF\n",
            "OFF BINARY\n1 0 0\n",
            "XOFF\n",
            "PLY\n",
            "nOFF 4\n",
        ] {
            let e = parse(bad).unwrap_err();
            assert!(
                matches!(
                    e,
                    LoadError::MalformedHeader {
                        at: Location::Line(1),
                        ..
                    }
                ),
                "{bad:?}: {e}"
            );
        }
    }

    #[test]
    fn errors_name_the_line() {
        let path = Path::new("test.off");
        // truncated: promises 3 vertices, has 2
        let e = parse("OFF\n3 1 0\n0 0 0\n1 0 0\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::UnexpectedEof {
                    at: Location::Line(5),
                    ..
                }
            ),
            "{e}"
        );
        assert_eq!(e.path(), path);
        assert!(e.to_string().starts_with("test.off: line 5"), "{e}");
        // a vertex line with two coordinates
        let e = parse("OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::UnexpectedEof {
                    at: Location::Line(4),
                    what: EndOf::Line,
                    ..
                }
            ),
            "{e}"
        );
        // bad number
        let e = parse("OFF\n3 1 0\n0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n").unwrap_err();
        match &e {
            LoadError::UnparsableNumber { at, token, .. } => {
                assert_eq!(at, &Location::Line(4));
                assert_eq!(token, "zero");
            }
            other => panic!("{other}"),
        }
        // NaN coordinate
        let e = parse("OFF\n3 1 0\n0 0 0\n1 0 0\n0 nan 0\n3 0 1 2\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::NonFiniteCoordinate {
                    at: Location::Line(5),
                    vertex: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("OFF\n3 1 0\n0 0 0\ninf 0 0\n0 1 0\n3 0 1 2\n").unwrap_err();
        assert!(
            matches!(e, LoadError::NonFiniteCoordinate { vertex: 1, .. }),
            "{e}"
        );
        // index out of range, and negative
        let e = parse("OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 3\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::IndexOutOfRange {
                    at: Location::Line(7),
                    face: 1,
                    index: 3,
                    vertex_count: 3,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n").unwrap_err();
        assert!(
            matches!(e, LoadError::IndexOutOfRange { index: -1, .. }),
            "{e}"
        );
        // face with 2 vertices
        let e = parse("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::FaceTooSmall {
                    at: Location::Line(6),
                    face: 0,
                    vertices: 2,
                    ..
                }
            ),
            "{e}"
        );
        // face line shorter than its count
        let e = parse("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::UnexpectedEof {
                    at: Location::Line(6),
                    what: EndOf::Line,
                    ..
                }
            ),
            "{e}"
        );
        // missing counts
        let e = parse("OFF\n").unwrap_err();
        assert!(matches!(e, LoadError::UnexpectedEof { .. }), "{e}");
        let e = parse("").unwrap_err();
        assert!(matches!(e, LoadError::UnexpectedEof { .. }), "{e}");
        let e = parse("OFF\n-3 1 0\n").unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::MalformedHeader {
                    at: Location::Line(2),
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn huge_header_count_is_refused_without_allocating() {
        let mut text = String::from("OFF\n1000000000000 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
        while text.len() < 100 {
            text.push_str("# pad\n");
        }
        let e = parse(&text).unwrap_err();
        match e {
            LoadError::CountExceedsFile {
                at, count, element, ..
            } => {
                assert_eq!(at, Location::Line(2));
                assert_eq!(count, 1_000_000_000_000);
                assert_eq!(element, "vertices");
            }
            other => panic!("{other}"),
        }
        let e = parse("OFF\n3 99999999999999999999 0\n").unwrap_err();
        assert!(matches!(e, LoadError::UnparsableNumber { .. }), "{e}");
        // Plausible for the file size but not present: ends in an EOF error, not a panic.
        let e = parse("OFF\n3 30 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n# padding padding padding\n")
            .unwrap_err();
        assert!(
            matches!(
                e,
                LoadError::UnexpectedEof {
                    what: EndOf::File,
                    ..
                }
            ),
            "{e}"
        );
    }
}
