//! `diffsym run` end to end on real collections: bad files are reported and the rest go on,
//! reruns are served from earlier results, and a killed run restarts without duplicates or
//! partial files; the reporter's ε sweep and reflection planes against ground truth.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use diffsym_loader::shared_data_dir;

fn diffsym() -> Command {
    Command::new(env!("CARGO_BIN_EXE_diffsym"))
}

fn data() -> Option<PathBuf> {
    let data = shared_data_dir();
    if data.is_none() {
        eprintln!("skipping: no shared data folder (set DIFFSYM_DATA)");
    }
    data
}

fn summaries(out: &Path) -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("summary.json").exists())
        .collect();
    found.sort();
    found
}

fn temporaries(out: &Path) -> Vec<PathBuf> {
    walk(out)
        .into_iter()
        .filter(|p| p.file_name().unwrap().to_string_lossy().ends_with(".tmp"))
        .collect()
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut all = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            all.extend(walk(&path));
        } else {
            all.push(path);
        }
    }
    all
}

#[test]
fn camel_and_bad_with_broken_files_report_every_failure_and_finish_the_rest() {
    let Some(data) = data() else { return };
    let broken = tempfile::tempdir().unwrap();
    let good = std::fs::read(data.join("camel/camel-gallop-01.off")).unwrap();
    std::fs::write(broken.path().join("truncated.off"), &good[..good.len() / 3]).unwrap();
    std::fs::write(
        broken.path().join("random.ply"),
        (0..5000u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 24) as u8)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    std::fs::write(broken.path().join("empty.obj"), b"").unwrap();
    let out = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| {
        diffsym()
            .arg("run")
            .arg(data.join("camel"))
            .arg(data.join("bad"))
            .arg(broken.path())
            .arg("--out")
            .arg(out.path())
            .arg("--cache")
            .arg(cache.path())
            .args(["-k", "30", "--refine", "0"])
            .args(extra)
            .output()
            .unwrap()
    };
    let first = run(&[]);
    let stdout = String::from_utf8_lossy(&first.stdout);
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(
        !first.status.success(),
        "failures make the exit code non-zero"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    for name in ["truncated.off", "random.ply", "empty.obj"] {
        let line = stderr
            .lines()
            .find(|l| l.contains(name) && l.trim_start().starts_with("failed"))
            .unwrap_or_else(|| panic!("{name} not reported:\n{stderr}"));
        assert!(line.contains("[load]"), "failure names its stage: {line}");
    }
    assert!(stdout.contains("18 meshes: 15 done, 0 cached"), "{stdout}");
    let done = summaries(out.path());
    assert_eq!(done.len(), 15, "every good mesh has a summary: {done:?}");
    let summary: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.path().join("bun000_rangescan.off/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["vertices"], 40256);
    assert_eq!(summary["eigenvalues"].as_array().unwrap().len(), 30);
    assert_eq!(
        summary["report"]["input"]["isolated_vertices"], 11,
        "the scan's defects are reported"
    );
    assert!(out.path().join("run.arrow").exists());

    let second = run(&[]);
    let stdout = String::from_utf8_lossy(&second.stdout);
    assert!(
        stdout.contains("18 meshes: 0 done, 15 cached"),
        "a rerun is all cached: {stdout}"
    );

    let forced = run(&["--force"]);
    let stdout = String::from_utf8_lossy(&forced.stdout);
    assert!(stdout.contains("18 meshes: 15 done, 0 cached"), "{stdout}");
    let summary: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.path().join("camel-gallop-05.off/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        summary["eigenbasis"]["cache"], "hit",
        "--force recomputes, the eigenbasis cache still serves"
    );
    assert!(temporaries(out.path()).is_empty());
}

#[test]
fn a_killed_run_restarts_without_duplicates_or_partial_files() {
    let Some(data) = data() else { return };
    let out = tempfile::tempdir().unwrap();
    let start = || {
        diffsym()
            .arg("run")
            .arg(data.join("shrec16"))
            .arg("--out")
            .arg(out.path())
            .args([
                "--no-cache",
                "-k",
                "60",
                "--refine",
                "0",
                "--workers",
                "eigen=1",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut child = start();
    let deadline = Instant::now() + Duration::from_secs(120);
    while summaries(out.path()).len() < 3 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = summaries(out.path()).len();
    assert!(
        (3..15).contains(&before),
        "killed part-way: {before} of 15 done"
    );
    for summary in summaries(out.path()) {
        let parsed: Result<serde_json::Value, _> =
            serde_json::from_slice(&std::fs::read(summary.join("summary.json")).unwrap());
        assert!(parsed.is_ok(), "a summary left by the killed run is whole");
    }
    let restarted = diffsym()
        .arg("run")
        .arg(data.join("shrec16"))
        .arg("--out")
        .arg(out.path())
        .args(["--no-cache", "-k", "60", "--refine", "0"])
        .output()
        .unwrap();
    assert!(
        restarted.status.success(),
        "{}",
        String::from_utf8_lossy(&restarted.stderr)
    );
    let stdout = String::from_utf8_lossy(&restarted.stdout);
    assert!(
        stdout.contains(&format!("15 meshes: {} done, {before} cached", 15 - before)),
        "{stdout}"
    );
    assert_eq!(summaries(out.path()).len(), 15);
    let folders = std::fs::read_dir(out.path())
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().is_dir())
        .count();
    assert_eq!(folders, 15, "one output folder per mesh, none twice");
    assert!(
        temporaries(out.path()).is_empty(),
        "no partial files: {:?}",
        temporaries(out.path())
    );
}

#[test]
fn ctrl_c_drains_the_meshes_in_flight_and_the_next_run_resumes() {
    let Some(data) = data() else { return };
    let out = tempfile::tempdir().unwrap();
    let command = || {
        let mut c = diffsym();
        // The kids, then TOSCA: more meshes than the pipeline holds in flight (each stage's
        // queue and worker), so an interrupt after the first summary leaves some unstarted.
        c.arg("run")
            .arg(data.join("shrec16"))
            .arg(data.join("tosca"))
            .arg("--out")
            .arg(out.path())
            .args(["--no-cache", "-k", "60", "--refine", "0", "--queue", "1"]);
        c
    };
    let child = command()
        .args(["--workers", "eigen=1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while summaries(out.path()).is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let interrupt = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(interrupt.success());
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(130),
        "an interrupted run says so: {stderr}"
    );
    assert!(stderr.contains("interrupted"), "{stderr}");
    let finished = summaries(out.path()).len();
    assert!(
        (1..27).contains(&finished),
        "stopped early after draining: {finished}"
    );
    assert!(temporaries(out.path()).is_empty(), "nothing half-written");
    let resumed = command().output().unwrap();
    assert!(resumed.status.success());
    assert!(String::from_utf8_lossy(&resumed.stdout).contains(&format!("{finished} cached")));
    assert_eq!(summaries(out.path()).len(), 27);
}

#[test]
fn paths_on_stdin_are_a_collection_too() {
    let Some(data) = data() else { return };
    let out = tempfile::tempdir().unwrap();
    let mut child = diffsym()
        .args([
            "run",
            "-",
            "--no-cache",
            "-k",
            "20",
            "--refine",
            "0",
            "--out",
        ])
        .arg(out.path())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let list = format!(
        "{}\n\n{}\n",
        data.join("classic/bunny.off").display(),
        data.join("classic/cow.off").display()
    );
    std::io::Write::write_all(child.stdin.as_mut().unwrap(), list.as_bytes()).unwrap();
    drop(child.stdin.take());
    let output = child.wait_with_output().unwrap();
    assert_succeeded(&output);
    assert!(String::from_utf8_lossy(&output.stdout).contains("2 meshes: 2 done"));
    assert!(out.path().join("bunny.off/summary.json").exists());
    assert!(out.path().join("cow.off/summary.json").exists());
}

#[test]
fn a_full_run_writes_dense_maps_pictures_and_a_report_that_eval_scores() {
    let Some(data) = data() else { return };
    let out = tempfile::tempdir().unwrap();
    let output = diffsym()
        .args(["run", "--no-cache", "--out"])
        .arg(out.path())
        .arg("--data")
        .arg(&data)
        .arg(data.join("shrec16/kid00.off"))
        .output()
        .unwrap();
    assert_succeeded(&output);
    let dir = out.path().join("kid00.off");
    let summary = read_summary(&dir);
    let vertices = summary["vertices"].as_u64().unwrap() as usize;
    let refined: Vec<&serde_json::Value> = summary["symmetries"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["refined"] == true)
        .collect();
    assert_eq!(refined.len(), 2, "two of the screened symmetries");
    // The screened symmetries are the best few after the identity; the refined ones are those
    // nearest a functional isometry, and `best.corr` holds the nearest.
    let residual = |s: &serde_json::Value| s["functional_residual"].as_f64();
    let screened: Vec<&serde_json::Value> = summary["symmetries"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| residual(s).is_some())
        .collect();
    let mut ids: Vec<u64> = screened.iter().map(|s| s["id"].as_u64().unwrap()).collect();
    ids.sort_unstable();
    assert_eq!(ids, (1..=ids.len() as u64).collect::<Vec<_>>());
    // The list is the run's order: the identity, the refined ones (the best first), the rest.
    let listed = summary["symmetries"].as_array().unwrap();
    assert_eq!(listed[0]["kind"], "identity");
    assert_eq!(listed[1]["id"], summary["best"]);
    assert!(
        listed[1..=refined.len()]
            .iter()
            .all(|s| s["refined"] == true)
    );
    assert!(ids.len() >= 2 && ids.len() <= diffsym::pipeline::DEFAULT_SCREEN);
    let worst_refined = refined
        .iter()
        .filter_map(|s| residual(s))
        .fold(0.0, f64::max);
    for s in &screened {
        if s["refined"] == false {
            assert!(residual(s).unwrap() >= worst_refined, "{s}");
        }
    }
    let best = refined
        .iter()
        .find(|s| s["id"] == summary["best"])
        .expect("best is a refined symmetry");
    // best: the refined symmetry whose dense map is nearest a functional isometry.
    let refined_residual = |s: &serde_json::Value| s["gmds"]["functional_residual"].as_f64();
    assert!(refined_residual(best).is_some());
    assert!(
        refined
            .iter()
            .all(|s| refined_residual(s) >= refined_residual(best))
    );
    assert_eq!(best["kind"], "reflection");
    let gmds = &best["gmds"];
    assert!(gmds["stress_after"].as_f64().unwrap() < gmds["stress_before"].as_f64().unwrap());
    assert!(best["plane"]["normal"].is_array());
    // maps.arrow: one row per vertex per refined symmetry, the DESIGN §4 columns.
    let file = std::fs::File::open(dir.join("maps.arrow")).unwrap();
    let reader = arrow_ipc::reader::FileReader::try_new(file, None).unwrap();
    let names: Vec<String> = reader
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    assert_eq!(
        names,
        [
            "symmetry",
            "vertex",
            "image_vertex",
            "image_face",
            "u",
            "v",
            "w",
            "asymmetry",
            "asymmetry_rms"
        ]
    );
    let rows: usize = reader.map(|batch| batch.unwrap().num_rows()).sum();
    assert_eq!(rows, 2 * vertices);
    // best.corr: a line per input vertex.
    let corr = std::fs::read_to_string(dir.join("best.corr")).unwrap();
    assert_eq!(corr.lines().count(), vertices);
    for s in &refined {
        let id = &s["id"];
        for file in [
            format!("symmetry-{id}.png"),
            format!("asymmetry-{id}.png"),
            format!("symmetry-{id}.ply"),
            format!("asymmetry-{id}.ply"),
        ] {
            assert!(dir.join(&file).exists(), "{file}");
        }
    }
    // By default one symmetry space, at ε 0.3 doubled until 150 maps fit.
    let spaces = summary["symmetry_space"].as_array().unwrap();
    assert_eq!(spaces.len(), 1, "{spaces:?}");
    assert_eq!(spaces[0]["requested_epsilon"], 0.3);
    assert!(spaces[0]["maps"].as_u64().unwrap() >= 150, "{spaces:?}");
    // The data folder holds kid00's ground truth: the plane is measured against it.
    assert!(
        summary["ground_truth"]
            .as_str()
            .unwrap()
            .ends_with("shrec16/kid00_sym.txt"),
        "{}",
        summary["ground_truth"]
    );
    assert!(refined[0]["plane"]["angle_to_truth_degrees"].is_f64());
    let page = std::fs::read_to_string(out.path().join("report.html")).unwrap();
    assert!(
        page.contains("kid00.off/symmetry-1.png"),
        "report links the picture"
    );
    assert!(page.contains("kid00.off/symmetry-space.png"));
    // diffsym eval scores the dense map against the ground truth: the null pose's reflection
    // is found (measured d_C 0.006 on 1,000 vertices; the identity scores ~0.3).
    let (d_c, scored) = first_d_c(&data, out.path());
    assert!(d_c < 0.02, "d_C {d_c}: {scored}");
}

#[test]
fn a_geodesic_run_refines_in_the_geodesic_metric_and_finds_the_null_pose_reflection() {
    let Some(data) = data() else { return };
    let out = tempfile::tempdir().unwrap();
    let output = diffsym()
        .args(["run", "--no-cache", "--metric", "geodesic", "--out"])
        .arg(out.path())
        .arg("--data")
        .arg(&data)
        .arg(data.join("shrec16/kid00.off"))
        .output()
        .unwrap();
    assert_succeeded(&output);
    let summary = read_summary(&out.path().join("kid00.off"));
    let best = best_symmetry(&summary);
    assert_eq!(best["kind"], "reflection");
    // The stress is measured in the run's metric: GMDS lowered it in geodesics.
    let gmds = &best["gmds"];
    assert!(gmds["stress_after"].as_f64().unwrap() < gmds["stress_before"].as_f64().unwrap());
    let (d_c, scored) = first_d_c(&data, out.path());
    // Measured: 0.0010 (the same mesh with diffusion GMDS: 0.0011).
    assert!(d_c < 0.005, "d_C {d_c}: {scored}");
}

/// `diffsym eval --json` of a results folder: d_C of its first mesh, and the whole report.
fn first_d_c(data: &Path, out: &Path) -> (f64, serde_json::Value) {
    let scored = eval_json(data, out);
    let d_c = scored["meshes"][0]["score"]["d_c"].as_f64().unwrap();
    (d_c, scored)
}

/// `diffsym eval --json` of a results folder against the ground truth under `data`.
fn eval_json(data: &Path, out: &Path) -> serde_json::Value {
    let eval = diffsym()
        .args(["eval", "--json", "--data"])
        .arg(data)
        .arg(out)
        .output()
        .unwrap();
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    serde_json::from_slice(&eval.stdout).unwrap()
}

/// Writes the built-in demo figure (subdivision `level`: 4 gives 2,562 vertices) as OFF.
fn write_demo_figure(path: &Path, level: u32) {
    use std::fmt::Write as _;
    let ((positions, triangles), _) = diffsym_loader::procedural::demo_figure(level);
    let mut text = format!("OFF\n{} {} 0\n", positions.len(), triangles.len());
    for p in &positions {
        let _ = writeln!(text, "{:e} {:e} {:e}", p[0], p[1], p[2]);
    }
    for t in &triangles {
        let _ = writeln!(text, "3 {} {} {}", t[0], t[1], t[2]);
    }
    std::fs::write(path, text).unwrap();
}

/// Width and height of a PNG, from its IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[1..4], b"PNG", "{} is a PNG", path.display());
    let word = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    (word(16), word(20))
}

#[test]
fn an_epsilon_sweep_draws_a_panel_per_epsilon_and_records_each_map_count() {
    let input = tempfile::tempdir().unwrap();
    let mesh = input.path().join("figure.off");
    write_demo_figure(&mesh, 4);
    let out = tempfile::tempdir().unwrap();
    let output = diffsym()
        .args(["run", "--no-cache", "-k", "30", "--refine", "1"])
        .args(["--space-epsilon", "0.01,0.02,0.05", "--out"])
        .arg(out.path())
        .arg(&mesh)
        .output()
        .unwrap();
    assert_succeeded(&output);
    let dir = out.path().join("figure.off");
    let summary = read_summary(&dir);
    let spaces = summary["symmetry_space"].as_array().unwrap();
    let requested: Vec<f64> = spaces
        .iter()
        .map(|s| s["requested_epsilon"].as_f64().unwrap())
        .collect();
    assert_eq!(requested, [0.01, 0.02, 0.05], "in the order given");
    for space in spaces {
        assert_eq!(
            space["epsilon"], space["requested_epsilon"],
            "an explicit ε is not doubled: {space}"
        );
    }
    // Fig. 6: as ε grows, more maps are admissible (measured: 7, 31 and 400, the cap).
    let maps: Vec<u64> = spaces.iter().map(|s| s["maps"].as_u64().unwrap()).collect();
    assert!(maps.windows(2).all(|w| w[0] <= w[1]), "{maps:?}");
    assert!(maps[0] < maps[2], "{maps:?}");
    // One picture, three panels of 480 pixels side by side.
    let picture = dir.join("symmetry-space.png");
    assert_eq!(png_size(&picture).0, 3 * 480);
    let files: Vec<&str> = summary["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    assert_eq!(
        files.iter().filter(|f| **f == "symmetry-space.png").count(),
        1
    );
    // report.html shows it, captioned with each ε's count.
    let page = std::fs::read_to_string(out.path().join("report.html")).unwrap();
    assert!(
        page.contains("<img class=\"space\" src=\"figure.off/symmetry-space.png\""),
        "{page}"
    );
    assert!(
        page.contains(&format!("ε 0.01: {} maps", maps[0])),
        "{page}"
    );
    assert!(page.contains(&format!("ε 0.02: {} maps", maps[1])));
    // No ground truth exists for this mesh: none is guessed.
    assert!(summary["ground_truth"].is_null());
    let reflection = summary["symmetries"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["refined"] == true)
        .unwrap();
    assert!(reflection["plane"].is_object(), "{reflection}");
    assert!(reflection["plane"]["angle_to_truth_degrees"].is_null());
}

#[test]
fn a_tosca_null_poses_reflection_plane_is_within_5_degrees_of_the_truths() {
    let Some(data) = data() else { return };
    let out = tempfile::tempdir().unwrap();
    let output = diffsym()
        .args(["run", "--no-cache", "-k", "50", "--refine", "1", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(out.path())
        .arg(data.join("tosca/cat0.off"))
        .output()
        .unwrap();
    assert_succeeded(&output);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("cat0.off/summary.json")).unwrap())
            .unwrap();
    // cat0..cat3 share tosca/cat.sym, found by the mesh's name in the data folder (the run's
    // mesh id, `cat0.off`, would not find it).
    assert_eq!(
        summary["ground_truth"].as_str().map(PathBuf::from),
        Some(data.join("tosca/cat.sym"))
    );
    let best = best_symmetry(&summary);
    assert_eq!(best["kind"], "reflection");
    // The plane of the dense map's pairs against the plane of the same vertices paired by
    // the truth (measured at k = 50: 0.05° to 0.27° as GMDS changed).
    let angle = best["plane"]["angle_to_truth_degrees"].as_f64().unwrap();
    assert!((0.0..5.0).contains(&angle), "{angle}°");
    let page = std::fs::read_to_string(out.path().join("report.html")).unwrap();
    assert!(page.contains(&format!("<td>{angle:.2}°</td>")), "{page}");
}

/// Fails the test with the command's stderr unless it exited successfully.
fn assert_succeeded(output: &std::process::Output) {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

/// The symmetry a `summary.json` names best.
fn best_symmetry(summary: &serde_json::Value) -> &serde_json::Value {
    summary["symmetries"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == summary["best"])
        .expect("a best symmetry")
}

/// The `summary.json` of one mesh's result folder.
fn read_summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap()
}

/// The dense maps' accuracy over the shared TOSCA and SHREC'16 sets, as `diffsym run` then
/// `diffsym eval` measure it (the README's accuracy table): the targets of median d_C
/// ≤ 0.005 over TOSCA (measured 0.0020, largest michael2 0.0110) and ≤ 0.01 over the glued
/// kids 01-14 (measured 0.0009), and no mesh above 0.05 (kid12 0.0023 and david1 0.0013
/// through the triangulation's own reflection, where no candidate's dense map was
/// confirmed). Then the run's ranking, from the same run: the symmetry that `summary.json`
/// lists first after the identity is the best dense map, and it is the reflection (most of
/// its representatives' images within 0.1·√area of their true partners) on every TOSCA mesh
/// and every kid; of their representatives 97 % (TOSCA, 116 of 120) and 97 % (kids, 134 of
/// 138) lie within 0.05·√area, and ≥ 90 % of a mesh's own on 10 of the 12 TOSCA meshes (not
/// michael1, michael2: 8 of 10) and 14 of the 15 kids (not kid13: 8 of 10).
#[test]
fn tosca_and_glued_kids_dense_maps_hold_their_measured_accuracy() {
    let Some(data) = data() else { return };
    let out = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let output = diffsym()
        .arg("run")
        .arg(data.join("tosca"))
        .arg(data.join("shrec16"))
        .arg("--out")
        .arg(out.path())
        .arg("--cache")
        .arg(cache.path())
        .output()
        .unwrap();
    assert_succeeded(&output);
    let scored = eval_json(&data, out.path());
    let d_c = |set: &str, except: Option<&str>| -> Vec<f64> {
        let mut all: Vec<f64> = scored["meshes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| {
                let name = m["name"].as_str().unwrap();
                name.starts_with(set) && except.is_none_or(|e| !name.ends_with(e))
            })
            .map(|m| m["score"]["d_c"].as_f64().unwrap())
            .collect();
        all.sort_by(f64::total_cmp);
        all
    };
    let median = |v: &[f64]| (v[(v.len() - 1) / 2] + v[v.len() / 2]) / 2.0;
    let tosca = d_c("tosca/", None);
    let kids = d_c("shrec16/", Some("kid00.off"));
    assert_eq!((tosca.len(), kids.len()), (12, 14), "{scored}");
    eprintln!("TOSCA d_C {tosca:.4?}\nkids 01-14 d_C {kids:.4?}");
    assert!(median(&tosca) <= 0.005, "TOSCA median {}", median(&tosca));
    assert!(tosca.iter().all(|&d| d <= 0.05), "TOSCA {tosca:?}");
    assert!(median(&kids) <= 0.01, "kids median {}", median(&kids));
    assert!(kids.iter().all(|&d| d <= 0.05), "kids {kids:?}");

    for dir in summaries(out.path()) {
        let summary = read_summary(&dir);
        let symmetries = summary["symmetries"].as_array().unwrap();
        assert_eq!(symmetries[0]["kind"], "identity", "{}", dir.display());
        assert_eq!(symmetries[1]["id"], summary["best"], "{}", dir.display());
        assert!(symmetries[1]["dense_pairs"].is_array(), "{}", dir.display());
    }
    // Per group, eval's aggregate: on how many meshes most representatives lie within 0.1
    // (the reflection first) and the pooled fraction of those meshes' within 0.05.
    let group = |name: &str| -> (u64, u64, f64) {
        let aggregate = scored["aggregates"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| a["group"] == name)
            .unwrap();
        let r = &aggregate["representatives"];
        let count = |key: &str| r[key].as_u64().unwrap();
        (
            count("meshes"),
            count("reflection_first"),
            r["within_0_05"].as_f64().unwrap(),
        )
    };
    // Per mesh: a line, and whether ≥ 90 % of its own lie within 0.05 where it is first.
    let accurate = |set: &str| -> (usize, Vec<String>) {
        let mut lines = Vec::new();
        let mut accurate = 0;
        for m in scored["meshes"].as_array().unwrap() {
            let name = m["name"].as_str().unwrap();
            if name.starts_with(set) {
                let reps = &m["score"]["representatives"];
                let (near, exact) = (reps["within_0_1"].as_f64(), reps["within_0_05"].as_f64());
                lines.push(format!("{name} {near:?} {exact:?}"));
                accurate += (near.unwrap() * 3.0 >= 2.0 && exact.unwrap() >= 0.9) as usize;
            }
        }
        (accurate, lines)
    };
    let ((tosca_meshes, tosca_first, tosca_pooled), (tosca_accurate, tosca_lines)) =
        (group("tosca"), accurate("tosca/"));
    let ((kid_meshes, kids_first, kids_pooled), (kids_accurate, kid_lines)) =
        (group("shrec16"), accurate("shrec16/"));
    eprintln!(
        "reflection first: TOSCA {tosca_first}/{tosca_meshes} ({tosca_accurate} accurate, \
         {tosca_pooled:.3} of their representatives), kids {kids_first}/{kid_meshes} \
         ({kids_accurate}, {kids_pooled:.3})\n{tosca_lines:#?}\n{kid_lines:#?}"
    );
    assert_eq!((tosca_meshes, kid_meshes), (12, 15));
    assert_eq!(tosca_first, 12, "{tosca_lines:#?}");
    assert_eq!(kids_first, 15, "{kid_lines:#?}");
    // The target: ≥ 90 % of those meshes' representatives (measured 0.967 and 0.971).
    assert!(
        tosca_pooled >= 0.9 && kids_pooled >= 0.9,
        "{tosca_pooled} {kids_pooled}"
    );
    // Floors: the measured 10 TOSCA meshes less a margin of one, and the measured 14 kids (15
    // before the free vertices walked from their neighbours' images: kid13 is at 8 of 10).
    assert!(tosca_accurate >= 9, "{tosca_lines:#?}");
    assert!(kids_accurate >= 14, "{kid_lines:#?}");
}

/// A mesh whose halves are triangulated differently has no symmetry of its triangulation to
/// snap onto, so its dense map is the spectral one throughout: kid00 with one side
/// re-triangulated by `diffsym perturb` (edge splits and in-plane flips, positions kept),
/// scored against the carried-over truth on every vertex. Measured: d_C 0.00078, every
/// vertex within 0.05·√area; 0.00155 (0.996) with each vertex walking only from its own
/// image ([`diffsym_gmds::polish_from_neighbours`]).
#[test]
fn a_null_pose_triangulated_differently_on_one_side_keeps_an_accurate_spectral_map() {
    let Some(data) = data() else { return };
    let work = tempfile::tempdir().unwrap();
    let mesh = work.path().join("kid00_retriangulated.off");
    let output = diffsym()
        .arg("perturb")
        .arg(data.join("shrec16/kid00.off"))
        .arg("--out")
        .arg(&mesh)
        .args([
            "--contacts",
            "0",
            "--retriangulate",
            "--seed",
            "1",
            "--truth",
        ])
        .arg(data.join("shrec16/kid00_sym.txt"))
        .output()
        .unwrap();
    assert_succeeded(&output);
    let out = work.path().join("out");
    let output = diffsym()
        .arg("run")
        .arg(&mesh)
        .arg("--out")
        .arg(&out)
        .arg("--no-cache")
        .output()
        .unwrap();
    assert_succeeded(&output);
    let dir = out.join("kid00_retriangulated.off");
    let summary = read_summary(&dir);
    let best = best_symmetry(&summary);
    assert_eq!(best["gmds"]["snapped"].as_f64(), Some(0.0), "{best}");
    let eval = diffsym()
        .args(["eval", "--json", "--samples", "all", "--mesh"])
        .arg(&mesh)
        .arg("--map")
        .arg(dir.join("best.corr"))
        .arg("--truth")
        .arg(work.path().join("kid00_retriangulated_sym.txt"))
        .output()
        .unwrap();
    assert_succeeded(&eval);
    let scored: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    let d_c = scored["meshes"][0]["score"]["d_c"].as_f64().unwrap();
    eprintln!("kid00 re-triangulated on one side: d_C {d_c:.5}");
    assert!(d_c < 0.0012, "d_C {d_c}: {scored}");
}
