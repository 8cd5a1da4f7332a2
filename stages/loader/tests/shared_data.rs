//! Loads the shared test meshes (research data, found through `shared_data_dir()`): every
//! mesh file loads or fails with a clear error, never a panic; the statistics block of the
//! folder's README.md is reproduced; and specific facts about the classic models hold.
//! Skips, printing why, when the folder is not there.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use diffsym_loader::{Mesh, clean, load_mesh, read_mesh, shared_data_dir};

fn data_dir() -> Option<PathBuf> {
    let dir = shared_data_dir();
    if dir.is_none() {
        println!(
            "skipped: no shared data folder (set DIFFSYM_DATA, or have shared/data beside an \
             ancestor of the current directory)"
        );
    }
    dir
}

fn mesh_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            mesh_files(&path, out);
        } else if let Some(ext) = path.extension().and_then(|e| e.to_str())
            && ["off", "ply", "obj"].contains(&ext.to_ascii_lowercase().as_str())
        {
            out.push(path);
        }
    }
}

#[test]
fn every_mesh_file_loads_or_fails_cleanly() {
    let Some(dir) = data_dir() else { return };
    let mut files = Vec::new();
    mesh_files(&dir, &mut files);
    assert!(!files.is_empty(), "no mesh files under {}", dir.display());
    let mut panicked = Vec::new();
    for path in &files {
        let start = Instant::now();
        let result = std::panic::catch_unwind(|| load_mesh(path));
        let ms = start.elapsed().as_secs_f64() * 1e3;
        let name = path
            .strip_prefix(&dir)
            .unwrap_or(path)
            .display()
            .to_string();
        match result {
            Ok(Ok(mesh)) => println!(
                "{name}: {} vertices, {} triangles, {} components, {ms:.1} ms",
                mesh.report.vertices, mesh.report.triangles, mesh.report.components
            ),
            Ok(Err(e)) => {
                println!("{name}: error: {e}");
                assert_eq!(e.path(), path.as_path(), "error must name the file: {e}");
                assert!(
                    e.to_string().starts_with(&path.display().to_string()),
                    "{e}"
                );
            }
            Err(_) => panicked.push(name),
        }
    }
    assert!(panicked.is_empty(), "panicked on {panicked:?}");
    println!("{} mesh files checked", files.len());
}

/// One line of the README statistics block.
#[derive(Debug)]
struct Expected {
    file: String,
    vertices: usize,
    faces: usize,
    euler: i64,
    extras: BTreeMap<String, String>,
}

/// Parses lines like `tosca/cat0.off\tV=27894 F=55712 euler=0 [boundary_edges=76]\tsource`
/// inside the README's fenced block; lines without statistics (ground-truth files) are
/// skipped.
fn readme_statistics(readme: &str) -> Vec<Expected> {
    let mut out = Vec::new();
    let mut in_block = false;
    for line in readme.lines() {
        if line.trim_start().starts_with("```") {
            in_block = !in_block;
            continue;
        }
        if !in_block {
            continue;
        }
        let mut fields = line.split('\t').filter(|f| !f.is_empty());
        let (Some(file), Some(stats)) = (fields.next(), fields.next()) else {
            continue;
        };
        if !stats.starts_with("V=") {
            continue;
        }
        let mut main = BTreeMap::new();
        let (head, extras) = match stats.split_once('[') {
            Some((head, rest)) => (head, rest.trim_end_matches(']')),
            None => (stats, ""),
        };
        for kv in head.split_whitespace() {
            if let Some((k, v)) = kv.split_once('=') {
                main.insert(k.to_owned(), v.to_owned());
            }
        }
        let extras = extras
            .split(',')
            .filter_map(|kv| kv.trim().split_once('='))
            .map(|(k, v)| (k.to_owned(), v.to_owned()))
            .collect();
        let number = |k: &str| main.get(k).and_then(|v| v.parse::<i64>().ok());
        out.push(Expected {
            file: file.to_owned(),
            vertices: number("V").expect("V") as usize,
            faces: number("F").expect("F") as usize,
            euler: number("euler").expect("euler"),
            extras,
        });
    }
    out
}

/// The README gives V, F and the Euler characteristic of every mesh, and lists the other
/// statistics only where they are non-zero (components only where there is more than one):
/// all of them must come out of `CleaningReport::input` exactly.
#[test]
fn readme_statistics_match() {
    let Some(dir) = data_dir() else { return };
    let readme = match std::fs::read_to_string(dir.join("README.md")) {
        Ok(text) => text,
        Err(e) => {
            println!("skipped: {}/README.md: {e}", dir.display());
            return;
        }
    };
    let expected = readme_statistics(&readme);
    assert!(
        expected.len() >= 40,
        "only {} statistics lines parsed",
        expected.len()
    );
    let mut mismatches = Vec::new();
    for e in &expected {
        let path = dir.join(&e.file);
        let mesh = match load_mesh(&path) {
            Ok(mesh) => mesh,
            Err(err) => {
                mismatches.push(format!("{}: {err}", e.file));
                continue;
            }
        };
        let r = &mesh.report;
        let number = |k: &str| -> usize {
            e.extras
                .get(k)
                .map_or(0, |v| v.parse().expect("README number"))
        };
        let mut check = |what: &str, got: i64, want: i64| {
            if got != want {
                mismatches.push(format!("{}: {what}: got {got}, README {want}", e.file));
            }
        };
        check("V", r.input_vertices as i64, e.vertices as i64);
        check("F", r.input_faces as i64, e.faces as i64);
        check("euler", r.input.euler_characteristic, e.euler);
        check(
            "boundary_edges",
            r.input.boundary_edges as i64,
            number("boundary_edges") as i64,
        );
        check(
            "nonmanifold_edges",
            r.input.non_manifold_edges as i64,
            number("nonmanifold_edges") as i64,
        );
        check(
            "duplicate_tris",
            r.input.duplicate_triangles as i64,
            number("duplicate_tris") as i64,
        );
        check(
            "isolated_verts",
            r.input.isolated_vertices as i64,
            number("isolated_verts") as i64,
        );
        let components = e
            .extras
            .get("components")
            .map_or(1, |v| v.parse().expect("number"));
        check("components", r.input.components as i64, components);
        if let Some(sizes) = e.extras.get("polygon_sizes") {
            let got: Vec<String> = r
                .face_sizes
                .iter()
                .map(|s| s.vertices.to_string())
                .collect();
            if got.join("/") != *sizes {
                mismatches.push(format!("{}: polygon_sizes {got:?} vs {sizes}", e.file));
            }
        }
        for key in e.extras.keys() {
            let known = [
                "boundary_edges",
                "nonmanifold_edges",
                "duplicate_tris",
                "isolated_verts",
                "components",
                "polygon_sizes",
            ];
            if !known.contains(&key.as_str()) {
                mismatches.push(format!("{}: README statistic {key} not checked", e.file));
            }
        }
    }
    assert!(
        mismatches.is_empty(),
        "{} mismatches:\n{}",
        mismatches.len(),
        mismatches.join("\n")
    );
    println!("{} README statistics lines reproduced", expected.len());
}

/// Loads `file`, printing the best of five read and clean times (the machine is shared,
/// so single runs are noisy; nothing is asserted about time).
fn load_timed(dir: &Path, file: &str) -> Option<Mesh> {
    let path = dir.join(file);
    if !path.exists() {
        println!("skipped: {} is not there", path.display());
        return None;
    }
    let (mut best_read, mut best_clean) = (f64::INFINITY, f64::INFINITY);
    let mut mesh = None;
    for _ in 0..5 {
        let start = Instant::now();
        let raw = read_mesh(&path).unwrap_or_else(|e| panic!("{e}"));
        let read = start.elapsed().as_secs_f64() * 1e3;
        let start = Instant::now();
        mesh = Some(clean(raw).unwrap_or_else(|e| panic!("{e}")));
        let cleaned = start.elapsed().as_secs_f64() * 1e3;
        best_read = best_read.min(read);
        best_clean = best_clean.min(cleaned);
    }
    println!(
        "timing {file}: read {best_read:.1} ms + clean {best_clean:.1} ms = {:.1} ms (best of 5)",
        best_read + best_clean
    );
    mesh
}

#[test]
fn classic_models() {
    let Some(dir) = data_dir() else { return };
    if let Some(igea) = load_timed(&dir, "classic/igea.ply") {
        let r = &igea.report;
        assert_eq!(r.format, diffsym_loader::MeshFormat::PlyBinaryLittleEndian);
        assert_eq!((r.vertices, r.triangles), (134_345, 268_686));
        assert_eq!(r.input_faces, 268_686);
        assert_eq!(r.strip_degenerate_triangles_skipped, 0);
        assert_eq!(r.kept.euler_characteristic, 2);
        assert_eq!(r.genus, Some(0));
        // strips alternate orientation; decoded right, the surface is consistently oriented
        assert!(r.kept.consistently_oriented);
    }
    if let Some(david) = load_timed(&dir, "tosca/david1.off") {
        let r = &david.report;
        assert_eq!((r.vertices, r.triangles), (52_565, 105_032));
        assert_eq!(david.vertex_to_input, (0..52_565).collect::<Vec<u32>>());
    }
    if let Some(ogre) = load_timed(&dir, "classic/ogre.obj") {
        let r = &ogre.report;
        println!("{r}");
        assert_eq!(r.components, 44);
        assert_eq!(r.component_sizes.len(), 44);
        assert_eq!(r.dropped_components.components, 43);
        let dropped = r.degenerate_faces_dropped + r.duplicate_faces_dropped;
        println!("ogre: {dropped} triangles dropped before splitting components");
        assert_eq!(
            r.component_sizes.iter().map(|c| c.triangles).sum::<usize>() + dropped,
            124_008
        );
        assert_eq!(r.vertices + r.dropped_components.vertices, 62_194);
        assert_eq!(r.triangles, r.component_sizes[0].triangles);
        assert!(
            r.component_sizes
                .windows(2)
                .all(|w| w[0].triangles >= w[1].triangles)
        );
        // the maps point into the file: a kept triangle's corners are its input face's
        let raw = read_mesh(&dir.join("classic/ogre.obj")).unwrap();
        for (t, tri) in ogre.triangles.iter().enumerate().step_by(97) {
            let face = ogre.triangle_to_input[t] as usize;
            let input = tri.map(|v| ogre.vertex_to_input[v as usize]);
            assert_eq!(raw.triangles[face], input, "triangle {t}");
        }
    }
    if let Some(kid) = load_timed(&dir, "shrec16/kid00.off") {
        let r = &kid.report;
        println!("{r}");
        assert_eq!(r.duplicate_faces_dropped, 1);
        assert_eq!(r.input.non_manifold_edges, 1);
    }
    if let Some(bunny) = load_timed(&dir, "classic/stanford-bunny.obj") {
        let r = &bunny.report;
        assert_eq!(r.input_vertices, 35_947);
        assert_eq!(r.unreferenced_vertices_dropped, 1_113);
        assert_eq!(r.vertices, 35_947 - 1_113);
        assert_eq!(r.input.euler_characteristic, -3);
        assert_eq!(r.boundary_loops, 5);
        assert_eq!(r.genus, Some(0));
    }
    if let Some(beast) = load_timed(&dir, "classic/beast.obj") {
        let r = &beast.report;
        assert_eq!(r.input_faces, 32_364);
        let sizes: Vec<(usize, usize)> =
            r.face_sizes.iter().map(|s| (s.vertices, s.faces)).collect();
        assert_eq!(sizes, vec![(3, 124), (4, 32_228), (5, 10), (6, 2)]);
        // a k-gon gives k - 2 triangles
        assert_eq!(r.input_triangles, 124 + 2 * 32_228 + 3 * 10 + 4 * 2);
        assert!(beast.triangle_to_input.windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(r.duplicate_faces_dropped, 2);
    }
}
