//! `diffsym perturb` end to end: a TOSCA mesh glued and re-triangulated, its files read back,
//! the same seed giving the same bytes; and the refusals.

use std::path::Path;
use std::process::{Command, Output};

use diffsym_loader::ground_truth::SymmetryGroundTruth;
use diffsym_loader::{load_mesh, shared_data_dir};

fn diffsym() -> Command {
    Command::new(env!("CARGO_BIN_EXE_diffsym"))
}

fn perturb_into(dir: &Path, input: &Path, truth: &Path) -> Output {
    let output = diffsym()
        .arg("perturb")
        .arg(input)
        .arg("--out")
        .arg(dir.join("centaur1_noisy.off"))
        .arg("--truth")
        .arg(truth)
        .args(["--asymmetric", "--retriangulate", "--seed", "11"])
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

#[test]
fn perturb_writes_a_glued_mesh_its_map_and_truth_and_repeats_byte_for_byte() {
    let Some(data) = shared_data_dir() else {
        println!("skipped: no shared data folder (set DIFFSYM_DATA)");
        return;
    };
    let (input, truth) = (
        data.join("tosca/centaur1.off"),
        data.join("tosca/centaur.sym"),
    );
    let (first, second) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let run = perturb_into(first.path(), &input, &truth);
    perturb_into(second.path(), &input, &truth);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("euler 2 -> 0, 1 contacts"), "{stdout}");
    let names = [
        "centaur1_noisy.off",
        "centaur1_noisy_map.txt",
        "centaur1_noisy_sym.txt",
        "centaur1_noisy_perturb.json",
    ];
    for name in names {
        let (a, b) = (
            std::fs::read(first.path().join(name)).unwrap(),
            std::fs::read(second.path().join(name)).unwrap(),
        );
        assert!(a == b, "{name} differs between two runs with one seed");
    }
    let mesh = load_mesh(&first.path().join(names[0])).unwrap();
    assert_eq!(mesh.report.kept.euler_characteristic, 0);
    assert_eq!(mesh.report.genus, Some(1));
    assert_eq!(mesh.report.components, 1);
    assert_eq!(mesh.report.kept.non_manifold_edges, 0);
    let map = diffsym_perturb::read_vertex_map(&first.path().join(names[1])).unwrap();
    assert_eq!(map.len(), mesh.positions.len());
    let new = map.iter().filter(|o| o.kept().is_none()).count();
    assert!(new > 1000, "{new} new vertices from the re-triangulation");
    // Kept vertices sit exactly where the input had them.
    let raw = diffsym_loader::read_mesh(&input).unwrap();
    for (v, o) in map.iter().enumerate() {
        if let Some(s) = o.kept() {
            assert_eq!(mesh.positions[v], raw.positions[s as usize], "vertex {v}");
        }
    }
    // The carried truth covers every kept vertex whose partner survived, and only those.
    let carried = SymmetryGroundTruth::read(&first.path().join(names[2]))
        .unwrap()
        .on_cleaned(&mesh);
    assert_eq!(carried.len(), mesh.positions.len());
    let source = SymmetryGroundTruth::read(&truth).unwrap();
    for (v, partner) in carried.iter().enumerate() {
        if let Some(w) = partner {
            let (s, t) = (map[v].kept().unwrap(), map[*w as usize].kept());
            assert_eq!(source.partner[s as usize], t, "vertex {v}");
        }
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(first.path().join(names[3])).unwrap()).unwrap();
    assert_eq!(report["seed"], 11);
    assert_eq!(report["euler_characteristic_after"], 0);
    assert_eq!(report["new_vertices"].as_u64().unwrap() as usize, new);
}

#[test]
fn perturb_refuses_an_output_that_is_not_off_and_asymmetry_without_truth() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("tetrahedron.off");
    std::fs::write(
        &input,
        "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
    )
    .unwrap();
    let output = diffsym()
        .arg("perturb")
        .arg(&input)
        .arg("--out")
        .arg(dir.path().join("noisy.ply"))
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("noisy.ply") && stderr.contains("must end in .off"),
        "{stderr}"
    );
    let output = diffsym()
        .arg("perturb")
        .arg(&input)
        .arg("--out")
        .arg(dir.path().join("noisy.off"))
        .arg("--asymmetric")
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("--truth"), "{stderr}");
    assert!(!dir.path().join("noisy.off").exists(), "nothing written");
}
