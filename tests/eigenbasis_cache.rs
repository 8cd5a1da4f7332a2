//! The eigenbasis cache: hits skip the solve, anything damaged is detected and recomputed,
//! and concurrent writers never expose a half-written file.

use std::path::Path;

use diffsym::cache::{EigenbasisCache, Lookup, cache_key};
use diffsym::spectrum::{CacheOutcome, compute_spectrum};
use diffsym_eigensolver::EigenParams;
use diffsym_loader::{Mesh, RawMesh, clean, procedural};
use faer::Par;

fn figure() -> Mesh {
    let ((positions, triangles), _) = procedural::demo_figure(3);
    clean(RawMesh {
        source: "figure.off".into(),
        input_faces: triangles.len(),
        triangle_to_input: (0..triangles.len() as u32).collect(),
        positions,
        triangles,
        ..Default::default()
    })
    .unwrap()
}

fn params() -> EigenParams {
    EigenParams {
        count: 20,
        ..Default::default()
    }
}

fn only_cache_file(dir: &Path) -> std::path::PathBuf {
    let files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

#[test]
fn second_computation_is_a_hit_with_identical_values() {
    let dir = tempfile::tempdir().unwrap();
    let cache = EigenbasisCache::new(dir.path());
    let mesh = figure();
    let first = compute_spectrum(&mesh, &params(), Some(&cache), Par::Seq).unwrap();
    assert_eq!(first.cache, CacheOutcome::Miss);
    let second = compute_spectrum(&mesh, &params(), Some(&cache), Par::Seq).unwrap();
    assert_eq!(second.cache, CacheOutcome::Hit);
    assert_eq!(first.basis.values, second.basis.values);
    assert_eq!(first.basis.vectors, second.basis.vectors);
    assert_eq!(first.basis.residuals, second.basis.residuals);
    // A parameter that changes the result changes the key.
    let other = EigenParams {
        count: 21,
        ..params()
    };
    assert_ne!(cache_key(&mesh, &params()), cache_key(&mesh, &other));
    assert!(matches!(
        cache.load(&cache_key(&mesh, &other), &mesh),
        Lookup::Miss
    ));
    // So does the mesh.
    let mut moved = mesh.clone();
    moved.positions[0][0] += 1e-9;
    assert_ne!(cache_key(&mesh, &params()), cache_key(&moved, &params()));
}

fn damaged_file_is_recomputed(damage: impl Fn(&mut Vec<u8>)) -> String {
    let dir = tempfile::tempdir().unwrap();
    let cache = EigenbasisCache::new(dir.path());
    let mesh = figure();
    let good = compute_spectrum(&mesh, &params(), Some(&cache), Par::Seq).unwrap();
    let path = only_cache_file(dir.path());
    let mut bytes = std::fs::read(&path).unwrap();
    damage(&mut bytes);
    std::fs::write(&path, &bytes).unwrap();
    let again = compute_spectrum(&mesh, &params(), Some(&cache), Par::Seq).unwrap();
    let CacheOutcome::Recomputed { reason } = again.cache else {
        panic!("damaged file was trusted: {:?}", again.cache);
    };
    assert_eq!(good.basis.values, again.basis.values);
    // The recomputed basis was stored again and now reads back.
    let third = compute_spectrum(&mesh, &params(), Some(&cache), Par::Seq).unwrap();
    assert_eq!(third.cache, CacheOutcome::Hit);
    reason
}

#[test]
fn truncated_file_is_detected_and_recomputed() {
    let reason = damaged_file_is_recomputed(|b| b.truncate(b.len() / 2));
    assert!(!reason.is_empty());
}

#[test]
fn flipped_value_bit_is_detected_by_the_checksum() {
    // Flip one bit well inside the data buffers (past the schema, before the footer).
    let reason = damaged_file_is_recomputed(|b| {
        let at = b.len() / 2;
        b[at] ^= 0x10;
    });
    assert!(
        reason.contains("checksum") || reason.contains("corrupt"),
        "{reason}"
    );
}

#[test]
fn garbage_and_empty_files_are_detected() {
    damaged_file_is_recomputed(|b| b.iter_mut().for_each(|x| *x = 0x5a));
    damaged_file_is_recomputed(|b| b.clear());
}

#[test]
fn a_file_for_another_mesh_under_this_key_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let cache = EigenbasisCache::new(dir.path());
    let mesh = figure();
    compute_spectrum(&mesh, &params(), Some(&cache), Par::Seq).unwrap();
    let path = only_cache_file(dir.path());
    let mut other = mesh.clone();
    other.vertex_to_input.reverse();
    let key = cache_key(&other, &params());
    std::fs::rename(&path, cache.path(&key)).unwrap();
    assert!(matches!(cache.load(&key, &other), Lookup::Corrupt(_)));
    assert!(!cache.path(&key).exists(), "an invalid file is deleted");
}

#[test]
fn concurrent_writers_never_expose_a_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = figure();
    let spectrum = compute_spectrum(&mesh, &params(), None, Par::Seq).unwrap();
    let key = cache_key(&mesh, &params());
    std::thread::scope(|scope| {
        for _ in 0..3 {
            scope.spawn(|| {
                let cache = EigenbasisCache::new(dir.path());
                for _ in 0..20 {
                    cache
                        .store(
                            &key,
                            &mesh,
                            &spectrum.operators.mass,
                            &params(),
                            &spectrum.basis,
                        )
                        .unwrap();
                }
            });
        }
        scope.spawn(|| {
            let cache = EigenbasisCache::new(dir.path());
            for _ in 0..200 {
                match cache.load(&key, &mesh) {
                    Lookup::Hit(basis) => assert_eq!(basis.values, spectrum.basis.values),
                    Lookup::Miss => {}
                    Lookup::Corrupt(reason) => panic!("reader saw a partial file: {reason}"),
                }
            }
        });
    });
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".tmp"))
        .collect();
    assert!(
        leftovers.is_empty(),
        "temporary files left behind: {leftovers:?}"
    );
}
