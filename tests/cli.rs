//! The `diffsym` binary end to end: inspect, eigen (with operator export), demo, and the
//! checks of run's flags.

use std::process::Command;

use diffsym_loader::shared_data_dir;

fn diffsym() -> Command {
    Command::new(env!("CARGO_BIN_EXE_diffsym"))
}

#[test]
fn demo_runs_every_stage_on_the_built_in_figure_and_finds_its_reflection_parity() {
    let out = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let status = diffsym()
        .args(["demo", "--out"])
        .arg(out.path())
        .arg("--cache")
        .arg(cache.path())
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let read = |path: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap()
    };
    let mesh = out.path().join("demo-figure.off");
    let summary = read(mesh.join("summary.json"));
    assert_eq!(summary["eigenvalues"].as_array().unwrap().len(), 100);
    let check = read(out.path().join("demo.json"));
    assert!(check["reflection_parity_error"].as_f64().unwrap() < 1e-6);
    // The best non-identity coarse symmetry is the figure's mirror: its images lie within
    // 0.05·√area of the true mirror images on average (the identity's lie ~0.4 away); GMDS
    // and the extension to every vertex bring the dense map (best.corr) within 0.002·√area
    // (measured 0.0003).
    let symmetries = summary["symmetries"].as_array().unwrap();
    assert_eq!(symmetries[0]["kind"], "identity");
    assert_eq!(symmetries[1]["kind"], "reflection");
    assert_eq!(symmetries[1]["refined"], true);
    let coarse = check["symmetries"].as_array().unwrap();
    assert!(
        coarse[1]["coarse_mirror_error"].as_f64().unwrap() < 0.05,
        "{}",
        coarse[1]
    );
    assert!(coarse[0]["coarse_mirror_error"].as_f64().unwrap() > 0.2);
    let dense = check["dense_mirror_error"].as_f64().unwrap();
    assert!(dense < 0.002, "{dense}");
    let gmds = &symmetries[1]["gmds"];
    assert!(
        gmds["stress_after"].as_f64().unwrap() < 0.01 * gmds["stress_before"].as_f64().unwrap()
    );
    assert!(gmds["involution"].as_f64().unwrap() > 0.99, "{gmds}");
    assert!(symmetries[1]["plane"]["normal"].is_array());
    for file in [
        "maps.arrow",
        "best.corr",
        "symmetry-1.png",
        "asymmetry-1.ply",
    ] {
        assert!(mesh.join(file).exists(), "{file}");
    }
    assert!(out.path().join("input/demo-figure.off").exists());
    assert!(out.path().join("report.html").exists());
    // Second run: served by the cache.
    let again = diffsym()
        .args(["demo", "--out"])
        .arg(out.path())
        .arg("--cache")
        .arg(cache.path())
        .output()
        .unwrap();
    assert!(again.status.success());
    assert_eq!(read(out.path().join("demo.json"))["cache"], "hit");
}

#[test]
fn eigen_prints_json_and_exports_matrix_market_operators() {
    let Some(data) = shared_data_dir() else {
        eprintln!("skipping: no shared data folder (set DIFFSYM_DATA)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let output = diffsym()
        .args([
            "eigen",
            "-k",
            "20",
            "--no-cache",
            "--json",
            "--export-operators",
        ])
        .arg(dir.path())
        .arg(data.join("classic/bunny.off"))
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let values: Vec<f64> = serde_json::from_value(json["eigenvalues"].clone()).unwrap();
    assert_eq!(values.len(), 20);
    assert!(values[0].abs() < 1e-8 && values[1] > 0.0);
    let residuals: Vec<f64> = serde_json::from_value(json["residuals"].clone()).unwrap();
    assert!(residuals.iter().all(|&r| r <= 1e-8));
    let stiffness = std::fs::read_to_string(dir.path().join("bunny.L.mtx")).unwrap();
    assert!(stiffness.starts_with("%%MatrixMarket matrix coordinate real symmetric\n3485 3485 "));
    let mass = std::fs::read_to_string(dir.path().join("bunny.A.mtx")).unwrap();
    assert_eq!(mass.lines().count(), 2 + 3485);
}

#[test]
fn inspect_reports_and_a_bad_path_fails_cleanly() {
    let Some(data) = shared_data_dir() else {
        eprintln!("skipping: no shared data folder (set DIFFSYM_DATA)");
        return;
    };
    let output = diffsym()
        .args(["inspect", "--json"])
        .arg(data.join("classic/ogre.obj"))
        .output()
        .unwrap();
    assert!(output.status.success());
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(json.as_array().unwrap().len(), 1);
    let missing = diffsym()
        .args(["inspect"])
        .arg(data.join("classic/ogre.obj"))
        .arg("/nonexistent/mesh.off")
        .output()
        .unwrap();
    assert!(
        !missing.status.success(),
        "a missing file makes the exit code non-zero"
    );
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(
        stderr.contains("/nonexistent/mesh.off"),
        "the error names the file: {stderr}"
    );
    assert!(!stderr.contains("panicked"));
    let stdout = String::from_utf8_lossy(&missing.stdout);
    assert!(
        stdout.contains("ogre.obj"),
        "the good file is still reported"
    );
}

#[test]
fn run_refuses_a_space_epsilon_that_is_not_positive_before_reading_any_mesh() {
    let out = tempfile::tempdir().unwrap();
    for bad in ["0", "0.1,nan", "0.2,x"] {
        let output = diffsym()
            .args([
                "run",
                "/nonexistent/mesh.off",
                "--space-epsilon",
                bad,
                "--out",
            ])
            .arg(out.path())
            .output()
            .unwrap();
        assert!(!output.status.success(), "{bad} accepted");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            stderr.contains("--space-epsilon") && stderr.contains("not a positive number"),
            "{bad}: {stderr}"
        );
    }
    assert_eq!(
        std::fs::read_dir(out.path()).unwrap().count(),
        0,
        "nothing written"
    );
}
