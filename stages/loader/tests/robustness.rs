//! Property tests: random bytes, and random mutations and truncations of valid OFF, OBJ and
//! PLY (ASCII, binary both endians, strips) files, never make the readers or `clean`
//! panic; whatever they accept satisfies the `Mesh` invariants.

use std::path::Path;

use diffsym_loader::{FileKind, Mesh, RawMesh, clean, parse_bytes};
use proptest::prelude::*;
use proptest::sample::Index;

fn valid_off() -> Vec<u8> {
    b"OFF\n# a square pyramid with a quad base\n5 5 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1\n\
      4 3 2 1 0\n3 0 1 4\n3 1 2 4 255 0 0\n3 2 3 4\n3 3 0 4\n"
        .to_vec()
}

fn valid_obj() -> Vec<u8> {
    b"# pyramid\no base\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 -1\n\
      f 4/1/1 3/1/1 2/1/1 1/1/1\no sides\nv 0.5 0.5 1\nf 1 2 -1\nf 2//1 3//1 5//1\n\
      f -3 -2 -1\nf 4 1 5\n"
        .to_vec()
}

fn valid_ascii_ply() -> Vec<u8> {
    b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n\
      property float z\nelement face 2\nproperty list uchar int vertex_indices\n\
      element tristrips 1\nproperty list int int vertex_indices\nend_header\n\
      0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1\n4 3 2 1 0\n3 0 1 4\n8 1 2 4 3 -1 3 0 4\n"
        .to_vec()
}

fn valid_binary_ply(big_endian: bool) -> Vec<u8> {
    let format = if big_endian {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let mut out = format!(
        "ply\nformat {format} 1.0\nelement vertex 5\nproperty double x\nproperty double y\n\
         property double z\nproperty uchar red\nelement face 2\n\
         property list uchar uint vertex_indices\nelement tristrips 1\n\
         property list int int vertex_indices\nend_header\n"
    )
    .into_bytes();
    let f64b = |v: f64| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let u32b = |v: u32| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let i32b = |v: i32| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    for p in [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.5, 0.5, 1.0],
    ] {
        for c in p {
            out.extend_from_slice(&f64b(c));
        }
        out.push(200);
    }
    for face in [&[3u32, 2, 1, 0][..], &[0, 1, 4]] {
        out.push(face.len() as u8);
        for &i in face {
            out.extend_from_slice(&u32b(i));
        }
    }
    let strip = [1, 2, 4, 3, -1, 3, 0, 4];
    out.extend_from_slice(&i32b(strip.len() as i32));
    for i in strip {
        out.extend_from_slice(&i32b(i));
    }
    out
}

fn samples() -> Vec<(FileKind, Vec<u8>)> {
    vec![
        (FileKind::Off, valid_off()),
        (FileKind::Obj, valid_obj()),
        (FileKind::Ply, valid_ascii_ply()),
        (FileKind::Ply, valid_binary_ply(false)),
        (FileKind::Ply, valid_binary_ply(true)),
    ]
}

/// Checks what every accepted mesh must satisfy.
fn check_raw(raw: &RawMesh) {
    assert_eq!(raw.triangles.len(), raw.triangle_to_input.len());
    let nv = raw.positions.len();
    assert!(raw.triangles.iter().flatten().all(|&v| (v as usize) < nv));
    assert!(raw.positions.iter().flatten().all(|c| c.is_finite()));
    assert!(
        raw.triangle_to_input
            .iter()
            .all(|&f| (f as usize) < raw.input_faces)
    );
}

fn check_mesh(mesh: &Mesh, raw: &RawMesh) {
    let nv = mesh.positions.len();
    assert_eq!(mesh.vertex_to_input.len(), nv);
    assert_eq!(mesh.triangle_to_input.len(), mesh.triangles.len());
    assert!(mesh.triangles.iter().flatten().all(|&v| (v as usize) < nv));
    assert!(
        mesh.vertex_to_input.windows(2).all(|w| w[0] < w[1]),
        "input order kept"
    );
    for (i, &input) in mesh.vertex_to_input.iter().enumerate() {
        assert_eq!(mesh.positions[i], raw.positions[input as usize]);
    }
    assert!(
        mesh.triangles
            .iter()
            .all(|[a, b, c]| a != b && b != c && a != c)
    );
    assert_eq!(mesh.report.vertices, nv);
    assert_eq!(mesh.report.triangles, mesh.triangles.len());
    assert_eq!(
        mesh.report.kept.euler_characteristic,
        mesh.report.euler_characteristic.kept
    );
    let _ = mesh.report.to_string();
}

/// Parses and, when that succeeds, cleans; panics only on a broken invariant.
fn exercise(kind: FileKind, bytes: &[u8]) {
    let name = match kind {
        FileKind::Off => "fuzz.off",
        FileKind::Obj => "fuzz.obj",
        FileKind::Ply => "fuzz.ply",
    };
    let path = Path::new(name);
    match parse_bytes(kind, bytes, path) {
        Ok(raw) => {
            check_raw(&raw);
            match clean(raw.clone()) {
                Ok(mesh) => check_mesh(&mesh, &raw),
                Err(e) => assert_eq!(e.path(), path),
            }
        }
        Err(e) => {
            assert_eq!(e.path(), path);
            assert!(!e.to_string().is_empty());
        }
    }
}

#[test]
fn samples_are_valid() {
    for (kind, bytes) in samples() {
        let raw = parse_bytes(kind, &bytes, Path::new("sample")).unwrap();
        let mesh = clean(raw).unwrap();
        assert_eq!(mesh.report.kept.euler_characteristic, 2, "{kind:?}");
        assert_eq!(mesh.triangles.len(), 6, "{kind:?}");
    }
}

/// One edit to a file.
#[derive(Debug, Clone)]
enum Edit {
    Set(Index, u8),
    Delete(Index),
    Insert(Index, Vec<u8>),
    Truncate(Index),
    Repeat(Index, Index),
}

fn edit() -> impl Strategy<Value = Edit> {
    let interesting = prop::sample::select(vec![
        &b"nan"[..],
        b"-1",
        b"0",
        b"-0",
        b"4294967295",
        b"99999999999999999999",
        b"1e400",
        b" ",
        b"\n",
        b"#",
        b"/",
        b"end_header\n",
        b"element vertex 1000000000000\n",
        b"property list uint uint vertex_indices\n",
        b"\xff\xfe",
        b"\0\0\0\0",
    ]);
    prop_oneof![
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
        any::<Index>().prop_map(Edit::Delete),
        (any::<Index>(), interesting).prop_map(|(i, s)| Edit::Insert(i, s.to_vec())),
        (any::<Index>(), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(i, s)| Edit::Insert(i, s)),
        any::<Index>().prop_map(Edit::Truncate),
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Edit::Repeat(a, b)),
    ]
}

fn apply(bytes: &mut Vec<u8>, edit: &Edit) {
    let len = bytes.len();
    if len == 0 {
        if let Edit::Insert(_, s) = edit {
            bytes.extend_from_slice(s);
        }
        return;
    }
    match edit {
        Edit::Set(i, b) => bytes[i.index(len)] = *b,
        Edit::Delete(i) => {
            bytes.remove(i.index(len));
        }
        Edit::Insert(i, s) => {
            let at = i.index(len + 1);
            bytes.splice(at..at, s.iter().copied());
        }
        Edit::Truncate(i) => bytes.truncate(i.index(len)),
        Edit::Repeat(a, b) => {
            let (x, y) = (a.index(len), b.index(len));
            let (start, end) = (x.min(y), x.max(y).min(x.min(y) + 64));
            let copy = bytes[start..end].to_vec();
            bytes.splice(end..end, copy);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2048, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600), kind in 0usize..3) {
        let kind = [FileKind::Off, FileKind::Obj, FileKind::Ply][kind];
        exercise(kind, &bytes);
        // and behind a plausible header
        let mut with_header = match kind {
            FileKind::Off => b"OFF\n".to_vec(),
            FileKind::Obj => b"v 0 0 0\n".to_vec(),
            FileKind::Ply => b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec(),
        };
        with_header.extend_from_slice(&bytes);
        exercise(kind, &with_header);
    }

    #[test]
    fn mutated_valid_files_never_panic(sample in 0usize..5, edits in prop::collection::vec(edit(), 1..6)) {
        let (kind, mut bytes) = samples().swap_remove(sample);
        for e in &edits {
            apply(&mut bytes, e);
        }
        exercise(kind, &bytes);
    }

    #[test]
    fn every_truncation_never_panics(sample in 0usize..5, cut in any::<Index>()) {
        let (kind, mut bytes) = samples().swap_remove(sample);
        let len = bytes.len();
        bytes.truncate(cut.index(len));
        exercise(kind, &bytes);
    }
}

#[test]
fn all_truncations_of_all_samples() {
    for (kind, bytes) in samples() {
        for cut in 0..bytes.len() {
            exercise(kind, &bytes[..cut]);
        }
    }
}
