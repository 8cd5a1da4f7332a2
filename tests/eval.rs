//! `diffsym eval` end to end on a tiny synthetic results folder: the procedural demo figure
//! (mirror-symmetric, its mirror map known) as the data, three results folders scored from
//! the command line.

use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

fn diffsym() -> Command {
    Command::new(env!("CARGO_BIN_EXE_diffsym"))
}

fn off(positions: &[[f64; 3]], triangles: &[[u32; 3]]) -> String {
    let mut text = format!("OFF\n{} {} 0\n", positions.len(), triangles.len());
    for p in positions {
        writeln!(text, "{} {} {}", p[0], p[1], p[2]).unwrap();
    }
    for t in triangles {
        writeln!(text, "3 {} {} {}", t[0], t[1], t[2]).unwrap();
    }
    text
}

fn lines(values: impl Iterator<Item = u32>) -> String {
    values.map(|v| format!("{v}\n")).collect()
}

/// One results folder: a minimal summary naming `mesh` and a plain 0-based map.
fn result(out: &Path, id: &str, mesh: &Path, map: &str) {
    let dir = out.join(id);
    std::fs::create_dir_all(&dir).unwrap();
    let summary = serde_json::json!({ "mesh": mesh, "seconds": 1.5, "tool": "test" });
    std::fs::write(dir.join("summary.json"), summary.to_string()).unwrap();
    std::fs::write(dir.join("map.txt"), map).unwrap();
}

#[test]
fn eval_scores_a_results_folder_reports_a_broken_mesh_and_writes_its_tables() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let ((positions, triangles), mirror) = diffsym_loader::procedural::demo_figure(3);
    let n = positions.len() as u32;
    let mesh = data.path().join("shrec16").join("figure.off");
    std::fs::create_dir_all(mesh.parent().unwrap()).unwrap();
    std::fs::write(&mesh, off(&positions, &triangles)).unwrap();
    // The ground truth, 1-based as SHREC'16 writes it.
    std::fs::write(
        data.path().join("shrec16").join("figure_sym.txt"),
        lines(mirror.iter().map(|m| m + 1)),
    )
    .unwrap();
    result(
        out.path(),
        "a_mirror",
        &mesh,
        &lines(mirror.iter().copied()),
    );
    result(out.path(), "b_identity", &mesh, &lines(0..n));
    result(out.path(), "c_short", &mesh, &lines(0..n - 1));

    let run = diffsym()
        .arg("eval")
        .arg(out.path())
        .arg("--data")
        .arg(data.path())
        .args(["--samples", "all"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert_eq!(run.status.code(), Some(1), "one mesh failed\n{stdout}");
    let table: Vec<&str> = stdout.lines().collect();
    assert!(table[0].starts_with("mesh"), "{stdout}");
    let fields = |line: &str| {
        line.split_whitespace()
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    let mirror_row = fields(table[1]);
    assert_eq!(mirror_row[0], "shrec16/figure.off");
    assert_eq!(mirror_row[1].parse::<f64>().unwrap(), 0.0, "{stdout}");
    assert_eq!(mirror_row[5], n.to_string(), "every vertex scored");
    let identity_d_c: f64 = fields(table[2])[1].parse().unwrap();
    assert!(identity_d_c > 0.1, "{stdout}");
    assert!(
        table[3].starts_with("c_short")
            && table[3].contains(&format!("{} map lines for a mesh of {n}", n - 1)),
        "{stdout}"
    );
    assert!(
        table[4].starts_with("all (2 meshes)") && table[4].contains("mean"),
        "{stdout}"
    );

    let eval_csv = std::fs::read_to_string(out.path().join("eval.csv")).unwrap();
    let rows: Vec<&str> = eval_csv.lines().collect();
    assert_eq!(rows.len(), 3, "{eval_csv}");
    assert!(
        rows[1].starts_with("a_mirror,shrec16/figure.off,0,1,1,1,"),
        "{eval_csv}"
    );
    // Counts, run seconds, evaluation seconds, then no representatives (the summaries here
    // list no symmetries).
    let fields: Vec<&str> = rows[1].split(',').collect();
    let n_text = n.to_string();
    assert_eq!(
        fields[8..16],
        [n_text.as_str(), &n_text, &n_text, "0", "0", "0", "0", "1.5"],
        "{eval_csv}"
    );
    assert!(fields[16].parse::<f64>().is_ok(), "{eval_csv}");
    assert_eq!(fields[17..], ["", "", ""], "{eval_csv}");
    assert!(
        out.path().join("curves.png").exists(),
        "the curves' picture"
    );
    let curves_csv = std::fs::read_to_string(out.path().join("curves.csv")).unwrap();
    let curves: Vec<&str> = curves_csv.lines().collect();
    assert_eq!(curves[0], "threshold,a_mirror,b_identity");
    assert_eq!(curves.len(), 102, "101 thresholds over [0, 0.25]");
    assert!(curves[101].starts_with("0.25,1,"), "{}", curves[101]);

    let json = diffsym()
        .args(["eval", "--json", "--samples", "100", "--mesh"])
        .arg(&mesh)
        .arg("--map")
        .arg(out.path().join("b_identity").join("map.txt"))
        .arg("--data")
        .arg(data.path())
        .output()
        .unwrap();
    assert!(
        json.status.success(),
        "{}",
        String::from_utf8_lossy(&json.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let score = &report["meshes"][0]["score"];
    assert_eq!(score["scored"], 100);
    let d_c = score["d_c"].as_f64().unwrap();
    assert!(
        (d_c - identity_d_c).abs() < 0.2 * identity_d_c,
        "{d_c} vs {identity_d_c}"
    );
    assert_eq!(
        report["meshes"][0]["score"]["curve"]["thresholds"]
            .as_array()
            .unwrap()
            .len(),
        101
    );
    assert!(report["written_to"].is_null());
}
