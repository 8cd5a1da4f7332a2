//! The files a person opens, made from the demo figure (mirror-symmetric under x → −x, built
//! in code): coloured PLY read back through the project's own loader, PNG renders, the
//! symmetry-space and error-curve plots, and `report.html` with its links — and, where
//! Chromium is installed, the page rendered headless to a screenshot.

use std::path::{Path, PathBuf};
use std::process::Command;

use diffsym_distance::{DiffusionEmbedding, DiffusionParams, SurfacePoint};
use diffsym_reporter::colour::{asymmetry_colours, symmetric_part_colours};
use diffsym_reporter::html::{
    Link, MeshReport, MetricsTable, RunReport, SymmetryRow, write_report_html,
};
use diffsym_reporter::plots::{
    ErrorCurve, SymmetrySpacePanel, write_error_curves_png, write_symmetry_space_png,
};
use diffsym_reporter::ply::write_coloured_ply;
use diffsym_reporter::render::{RenderParams, render_views, write_png};
use diffsym_reporter::{
    MapImages, classical_mds, fit_reflection_plane, local_asymmetry, sample_diameter,
};
use faer::{Mat, Par};

/// The demo figure (cleaned-mesh positions and triangles), its exact mirror map and its
/// diffusion embedding.
struct Demo {
    positions: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
    mirror: Vec<u32>,
    embedding: DiffusionEmbedding,
}

fn demo() -> Demo {
    let ((positions, triangles), mirror) = diffsym_loader::procedural::demo_figure(3);
    let operators = diffsym_laplacian::assemble(&positions, &triangles).unwrap();
    let basis = diffsym_eigensolver::solve(&operators, &Default::default(), Par::Seq).unwrap();
    let embedding = DiffusionEmbedding::new(&basis, &DiffusionParams::default()).unwrap();
    Demo {
        positions,
        triangles,
        mirror,
        embedding,
    }
}

#[test]
fn coloured_ply_reads_back_through_the_loader() {
    let d = demo();
    let colours: Vec<[u8; 3]> = (0..d.positions.len())
        .map(|v| [(v % 256) as u8, (v * 7 % 256) as u8, 200])
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("demo.ply");
    write_coloured_ply(&path, &d.positions, &d.triangles, &colours, "diffsym test").unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let header_end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let header = std::str::from_utf8(&bytes[..header_end]).unwrap();
    let n = d.positions.len();
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
    for line in [
        format!("element vertex {n}"),
        "property uchar red".into(),
        "property uchar green".into(),
        "property uchar blue".into(),
        format!("element face {}", d.triangles.len()),
        "property list uchar int vertex_indices".into(),
    ] {
        assert!(header.contains(&line), "header lacks {line:?}:\n{header}");
    }
    assert_eq!(bytes.len(), header_end + 15 * n + 13 * d.triangles.len());
    for v in [0, 1, n / 2, n - 1] {
        let at = header_end + 15 * v + 12;
        assert_eq!(&bytes[at..at + 3], &colours[v]);
    }
    let back = diffsym_loader::load_mesh(&path).unwrap();
    assert_eq!(back.positions.len(), n);
    assert_eq!(back.triangles, d.triangles);
    let worst = back
        .positions
        .iter()
        .zip(&d.positions)
        .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-6,
        "positions differ by {worst} after the f32 round trip"
    );
}

/// Writes a run folder like the pipeline's: one mesh folder with PLY and PNG files, the
/// symmetry space and error curves, and the report. Returns the report's path.
fn write_run(d: &Demo, root: &Path) -> PathBuf {
    let mesh_dir = root.join("demo");
    std::fs::create_dir_all(&mesh_dir).unwrap();
    let surface = diffsym_gmds::Surface::new(d.positions.len(), &d.triangles);
    let samples: Vec<u32> = (0..d.positions.len() as u32).step_by(5).collect();
    let point = |v: u32| -> SurfacePoint { surface.vertex_point(v).unwrap() };
    let sample_images: Vec<_> = samples
        .iter()
        .map(|&s| point(d.mirror[s as usize]))
        .collect();
    let vertex_images: Vec<_> = d.mirror.iter().map(|&m| point(m)).collect();
    let normaliser = sample_diameter(&d.embedding, &samples);
    let asymmetry = local_asymmetry(
        &d.embedding,
        MapImages {
            triangles: &d.triangles,
            samples: &samples,
            sample_images: &sample_images,
            vertex_images: &vertex_images,
        },
        normaliser,
        Par::Seq,
    )
    .unwrap();
    // The exact mirror of an exactly symmetric mesh: eq. 8 vanishes up to the eigensolver's
    // accuracy (measured below 1e-6).
    assert!(
        asymmetry.global < 1e-4,
        "mirror asymmetry {}",
        asymmetry.global
    );
    let pairs: Vec<(u32, u32)> = samples.iter().map(|&s| (s, d.mirror[s as usize])).collect();
    let plane = fit_reflection_plane(&d.positions, &pairs).unwrap();
    assert!((plane.normal[0] - 1.0).abs() < 1e-9 && plane.offset.abs() < 1e-9);
    let heat = asymmetry_colours(&asymmetry.per_vertex, 1e-3);
    let parts =
        symmetric_part_colours(&d.embedding, &d.triangles, &samples, &vertex_images).unwrap();
    write_coloured_ply(
        &mesh_dir.join("asymmetry.ply"),
        &d.positions,
        &d.triangles,
        &heat,
        "asymmetry",
    )
    .unwrap();
    write_coloured_ply(
        &mesh_dir.join("symmetry-1.ply"),
        &d.positions,
        &d.triangles,
        &parts,
        "parts",
    )
    .unwrap();
    let picture = render_views(
        &d.positions,
        &d.triangles,
        &parts,
        &[format!(
            "symmetry 1: reflection, distortion {:.4}",
            asymmetry.global
        )],
        &RenderParams::default(),
    )
    .unwrap();
    write_png(&mesh_dir.join("symmetry-1.png"), &picture).unwrap();
    // A symmetry space of maps on a ring with one low-distortion pair: MDS of their chord
    // distances; a second panel of a sweep holds the cheaper half of the maps.
    let angles: Vec<f64> = (0..40)
        .map(|i| i as f64 * std::f64::consts::TAU / 40.0)
        .collect();
    let distances = Mat::from_fn(40, 40, |i, j| {
        2.0 * ((angles[i] - angles[j]) / 2.0).sin().abs()
    });
    let space = classical_mds(distances.as_ref()).unwrap();
    let distortion: Vec<f64> = angles.iter().map(|a| 0.5 + 0.5 * (2.0 * a).cos()).collect();
    let cheaper: Vec<usize> = (0..40).filter(|&i| distortion[i] <= 0.5).collect();
    let cheaper_points: Vec<[f64; 2]> = cheaper.iter().map(|&i| space.coordinates[i]).collect();
    let cheaper_distortions: Vec<f64> = cheaper.iter().map(|&i| distortion[i]).collect();
    write_symmetry_space_png(
        &mesh_dir.join("symmetry-space.png"),
        &[
            SymmetrySpacePanel {
                title: "ε = 0.50, 20 maps",
                points: &cheaper_points,
                distortions: &cheaper_distortions,
            },
            SymmetrySpacePanel {
                title: "ε = 1.00, 40 maps",
                points: &space.coordinates,
                distortions: &distortion,
            },
        ],
        360,
    )
    .unwrap();
    write_error_curves_png(
        &root.join("error-curves.png"),
        &[ErrorCurve {
            label: "demo".into(),
            thresholds: (0..=50).map(|i| i as f64 * 0.005).collect(),
            fractions: (0..=50).map(|i| (i as f64 * 0.025).min(1.0)).collect(),
        }],
        "Princeton error curves",
    )
    .unwrap();
    let link = |label: &str, href: &str| Link {
        label: label.into(),
        href: href.into(),
    };
    let report = RunReport {
        title: "diffsym run".into(),
        summary: "1 mesh, diffusion metric".into(),
        meshes: vec![
            MeshReport {
                id: "demo".into(),
                vertices: d.positions.len(),
                faces: d.triangles.len(),
                symmetries: vec![
                    SymmetryRow {
                        id: 0,
                        kind: "identity".into(),
                        distortion: 0.0,
                        global_asymmetry: None,
                        plane: None,
                        plane_error_degrees: None,
                        picture: None,
                    },
                    SymmetryRow {
                        id: 1,
                        kind: "reflection".into(),
                        distortion: 0.0123,
                        global_asymmetry: Some(asymmetry.global),
                        plane: Some(plane),
                        plane_error_degrees: Some(0.5),
                        picture: Some("demo/symmetry-1.png".into()),
                    },
                ],
                timings: vec![("load".into(), 0.01), ("eigen".into(), 0.2)],
                thumbnail: Some("demo/symmetry-1.png".into()),
                files: vec![
                    link("asymmetry.ply", "demo/asymmetry.ply"),
                    link("symmetry-1.ply", "demo/symmetry-1.ply"),
                    link("missing.arrow", "demo/missing.arrow"),
                ],
                space_picture: Some(link(
                    "ε 0.50: 20 maps; ε 1.00: 40 maps",
                    "demo/symmetry-space.png",
                )),
                failure: None,
            },
            MeshReport {
                id: "broken<1>".into(),
                failure: Some("load: no faces".into()),
                ..Default::default()
            },
        ],
        stage_metrics: MetricsTable {
            columns: vec!["stage".into(), "items".into(), "busy (s)".into()],
            rows: vec![vec!["load".into(), "2".into(), "0.010".into()]],
        },
        run_files: vec![link("error curves", "error-curves.png")],
    };
    write_report_html(root, &report).unwrap()
}

#[test]
fn report_links_every_file_it_wrote_and_nothing_else() {
    let d = demo();
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(&d, dir.path());
    let page = std::fs::read_to_string(&path).unwrap();
    assert!(page.contains("<tr id=\"mesh-demo\">"));
    assert!(page.contains("<tr id=\"mesh-broken&lt;1&gt;\">"));
    assert!(page.contains("failed: load: no faces"));
    assert!(page.contains("<td>reflection</td>") || page.contains(">reflection</a>"));
    assert!(page.contains("<td>0.0123</td>"));
    assert!(page.contains("<tr><td>load</td><td>2</td><td>0.010</td></tr>"));
    assert!(page.contains("<h2>Symmetry space</h2>"));
    assert!(
        page.contains("<td>0.50°</td>"),
        "the plane's angle to the truth"
    );
    assert!(
        !page.contains("missing.arrow"),
        "a link to a file that does not exist"
    );
    let mut hrefs = 0;
    for piece in page
        .split("href=\"")
        .skip(1)
        .chain(page.split("src=\"").skip(1))
    {
        let target = &piece[..piece.find('"').unwrap()];
        assert!(
            dir.path().join(target).is_file(),
            "{target} is linked but absent"
        );
        hrefs += 1;
    }
    // Two PLY links, the symmetry's picture behind its kind, the thumbnail (link + img), the
    // symmetry-space sweep (link + img), one run file (link + img).
    assert_eq!(hrefs, 9, "{page}");
    assert!(!page.contains("http://") && !page.contains("https://") && !page.contains("<script"));
}

#[test]
fn report_renders_in_a_headless_browser() {
    let Some(browser) = ["chromium", "chromium-browser"].into_iter().find(|b| {
        Command::new(b)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    }) else {
        eprintln!("skipped: no chromium on PATH to render report.html");
        return;
    };
    let d = demo();
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(&d, dir.path());
    let profile = tempfile::tempdir().unwrap();
    let shot = std::env::var_os("DIFFSYM_REPORT_SCREENSHOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| dir.path().join("screenshot.png"));
    let status = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--window-size=1400,1000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", path.display()))
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut pixels).unwrap();
    assert_eq!((info.width, info.height), (1400, 1000));
    // The page is not blank: text, table rules and pictures leave many non-white pixels.
    let inked = pixels[..info.buffer_size()]
        .chunks(info.line_size / info.width as usize)
        .filter(|p| p[..3].iter().any(|&c| c < 200))
        .count();
    assert!(
        inked > 20_000,
        "only {inked} inked pixels in the screenshot"
    );
}
