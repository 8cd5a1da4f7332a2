//! Scoring on a real mesh with ground truth (SHREC'16 kid01: 8,608 vertices, glued contacts,
//! zeros for vertices without a partner). Skips with a printed reason when the shared data
//! folder is absent.

use std::path::Path;

use diffsym_evaluation::EvaluationError;
use diffsym_evaluation::maps::{IndexBase, PredictedMap, read_corr, read_truth};
use diffsym_evaluation::score::{MeshScore, ScoreParams, ScoringMesh, score, score_maps};
use faer::Par;

const MESH: &str = "shrec16/kid01.off";

/// The mesh, its ground truth over input vertices, and its raw triangles (input indices,
/// one per input face: the file is all triangles).
struct Setup {
    mesh: ScoringMesh,
    truth: Vec<Option<u32>>,
    faces: Vec<[u32; 3]>,
}

fn setup() -> Option<Setup> {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        println!("skipped: no shared data folder (set DIFFSYM_DATA)");
        return None;
    };
    let path = data.join(MESH);
    let truth_path = diffsym_loader::ground_truth::SymmetryGroundTruth::path_for(&data, MESH);
    let mesh = ScoringMesh::load(&path).unwrap();
    let truth = read_truth(&truth_path, IndexBase::One, mesh.input_vertices, &path).unwrap();
    let raw = diffsym_loader::read_mesh(&path).unwrap();
    assert_eq!(
        raw.triangles.len(),
        raw.input_faces,
        "{MESH} is all triangles"
    );
    Some(Setup {
        mesh,
        truth,
        faces: raw.triangles,
    })
}

fn params() -> ScoreParams {
    ScoreParams {
        samples: Some(500),
        ..ScoreParams::default()
    }
}

fn score_vertices(setup: &Setup, images: Vec<Option<u32>>) -> MeshScore {
    let map = PredictedMap::Vertices(images);
    score(
        &setup.mesh,
        &setup.truth,
        &map,
        Path::new("map.txt"),
        &[],
        &params(),
        Par::Seq,
    )
    .unwrap()
}

/// The truth as a `.corr` file: each partner as the corner of a face it is in, weight 1.
fn truth_as_corr(setup: &Setup) -> String {
    let mut face_of = vec![None; setup.mesh.input_vertices];
    for (f, tri) in setup.faces.iter().enumerate() {
        for (corner, &v) in tri.iter().enumerate() {
            face_of[v as usize].get_or_insert((f, corner));
        }
    }
    setup
        .truth
        .iter()
        .enumerate()
        .map(|(v, partner)| {
            let (face, corner) = face_of[partner.unwrap_or(v as u32) as usize].unwrap();
            let mut w = [0.0; 3];
            w[corner] = 1.0;
            format!("{} {} {} {}\n", face + 1, w[0], w[1], w[2])
        })
        .collect()
}

#[test]
fn ground_truth_scored_as_its_own_prediction_is_perfect() {
    let Some(setup) = setup() else { return };
    let s = score_vertices(&setup, setup.truth.clone());
    println!(
        "{MESH}: truth as prediction: d_C {}, scored {}, left out {:?}, diameter {:.4}",
        s.d_c, s.scored, s.left_out, s.diameter
    );
    assert_eq!(s.scored, 500);
    assert!(
        s.left_out.no_partner > 0,
        "kid01 has vertices without a partner"
    );
    assert_eq!(
        s.eligible + s.left_out.no_partner + s.left_out.dropped_by_cleaning,
        setup.mesh.input_vertices
    );
    assert!(s.d_c.abs() < 1e-12, "d_C {}", s.d_c);
    assert!(s.curve.fractions.iter().all(|&f| f == 1.0), "{:?}", s.curve);
    assert_eq!(s.correspondence_rate, 1.0);
    // Measured 1.283 (unit area): a standing child about 1.3 times as tall as √area.
    assert!(
        s.diameter > 1.0 && s.diameter < 1.6,
        "diameter {}",
        s.diameter
    );
}

#[test]
fn identity_scored_against_the_reflection_is_far_off() {
    let Some(setup) = setup() else { return };
    let identity = (0..setup.mesh.input_vertices as u32).map(Some).collect();
    let s = score_vertices(&setup, identity);
    println!(
        "{MESH}: identity against the reflection: d_C {:.4}, within 0.1 {:.3}, Kim {:.3}",
        s.d_c, s.within_0_1, s.correspondence_rate
    );
    // Measured d_C 0.302, Kim rate 0.218 (500 vertices): a limb's partner is the other
    // limb, a third of the diameter away; only vertices near the plane of symmetry score.
    assert!(s.d_c > 0.15, "d_C {}", s.d_c);
    assert!(
        s.correspondence_rate < 0.4,
        "Kim rate {}",
        s.correspondence_rate
    );
}

#[test]
fn a_map_off_by_one_edge_is_close_but_not_exact() {
    let Some(setup) = setup() else { return };
    // Each partner replaced by the next corner of the first face it is in: one edge away.
    let mut neighbour = vec![None; setup.mesh.input_vertices];
    for tri in &setup.faces {
        for c in 0..3 {
            neighbour[tri[c] as usize].get_or_insert(tri[(c + 1) % 3]);
        }
    }
    let shifted = setup
        .truth
        .iter()
        .map(|p| p.and_then(|p| neighbour[p as usize]))
        .collect();
    let s = score_vertices(&setup, shifted);
    let h = diffsym_distance::HeatGeodesic::new(
        &setup.mesh.mesh.positions,
        &setup.mesh.mesh.triangles,
        &setup.mesh.operators,
        &Default::default(),
        Par::Seq,
    )
    .unwrap()
    .mean_edge();
    println!(
        "{MESH}: one edge off: d_C {:.5}, mean error {:.5}, mean edge {h:.5}",
        s.d_c, s.mean_error
    );
    // The heat method sets one-ring distances to the exact edge lengths, so the mean error
    // is the mean length of the edges used, near the mesh's mean edge.
    assert!(
        s.mean_error > 0.5 * h && s.mean_error < 2.0 * h,
        "{} vs {h}",
        s.mean_error
    );
    // Measured d_C 0.0099 (mean error 0.0126 against a mean edge of 0.0135).
    assert!(s.d_c > 0.005 && s.d_c < 0.02, "d_C {}", s.d_c);
    assert_eq!(s.curve.fractions[0], 0.0, "no image is exact");
    assert_eq!(s.correspondence_rate, 1.0);
}

#[test]
fn a_corr_file_is_scored_like_the_vertex_map_and_a_bad_line_is_named() {
    let Some(setup) = setup() else { return };
    let dir = tempfile::tempdir().unwrap();
    let corr = dir.path().join("best.corr");
    let text = truth_as_corr(&setup);
    std::fs::write(&corr, &text).unwrap();
    let points = read_corr(&corr, setup.mesh.input_vertices, setup.mesh.input_faces()).unwrap();
    let map = PredictedMap::SurfacePoints(points);
    let s = score(
        &setup.mesh,
        &setup.truth,
        &map,
        &corr,
        &[],
        &params(),
        Par::Seq,
    )
    .unwrap();
    assert!(s.d_c.abs() < 1e-12, "d_C {}", s.d_c);
    assert!(s.curve.fractions.iter().all(|&f| f == 1.0), "{:?}", s.curve);

    let mut lines: Vec<&str> = text.lines().collect();
    let out_of_range = format!("{} 1 0 0", setup.faces.len() + 1);
    lines[99] = &out_of_range;
    std::fs::write(&corr, lines.join("\n")).unwrap();
    let e = read_corr(&corr, setup.mesh.input_vertices, setup.mesh.input_faces()).unwrap_err();
    assert!(matches!(e, EvaluationError::Parse { line: 100, .. }), "{e}");
    assert!(
        e.to_string()
            .contains("best.corr:100: face 17151 out of range"),
        "{e}"
    );
    lines[99] = "12 0.5 zero 0.5";
    std::fs::write(&corr, lines.join("\n")).unwrap();
    let e = read_corr(&corr, setup.mesh.input_vertices, setup.mesh.input_faces()).unwrap_err();
    assert!(
        e.to_string()
            .contains("best.corr:100: weight \"zero\" is not a number"),
        "{e}"
    );
}

/// Named vertices are scored one by one: under the identity each one's error is the geodesic
/// from it to its true partner, the same (up to the heat method's accuracy) as its partner's
/// error back to it; one without a partner is left unscored; under the truth all are exact.
#[test]
fn named_points_are_scored_one_by_one() {
    let Some(setup) = setup() else { return };
    let n = setup.mesh.input_vertices as u32;
    // Vertices whose partner's partner is themselves, other than themselves (so the error
    // is large), and one without a partner.
    let far: Vec<u32> = (0..n)
        .filter(|&v| {
            setup.truth[v as usize].is_some_and(|p| p != v && setup.truth[p as usize] == Some(v))
        })
        .step_by(499)
        .take(12)
        .collect();
    let without = (0..n).find(|&v| setup.truth[v as usize].is_none()).unwrap();
    let mut points = far.clone();
    points.extend(far.iter().map(|&v| setup.truth[v as usize].unwrap()));
    points.push(without);
    let score_points = |images: Vec<Option<u32>>| {
        let map = PredictedMap::Vertices(images);
        let s = score(
            &setup.mesh,
            &setup.truth,
            &map,
            Path::new("map.txt"),
            &points,
            &params(),
            Par::Seq,
        );
        s.unwrap().representatives.unwrap()
    };
    let named = score_points((0..n).map(Some).collect());
    assert_eq!(named.errors.len(), points.len());
    assert_eq!(named.errors[points.len() - 1], None, "no partner, no score");
    let mut apart: Vec<f64> = (0..far.len())
        .map(|i| {
            let (there, back) = (
                named.errors[i].unwrap(),
                named.errors[far.len() + i].unwrap(),
            );
            assert!(there > 0.02, "vertex {} error {there}", far[i]);
            (there - back).abs() / there
        })
        .collect();
    apart.sort_by(f64::total_cmp);
    // Measured on the 12 pairs: median 1.5 %, all but two within 6 %. Those two (30 % and
    // 49 %) are the heat method's error, not the scoring's: for vertices 2100 and 2417 the
    // fields read 0.41 and 0.61, the shortest edge path 0.63.
    let median = (apart[apart.len() / 2 - 1] + apart[apart.len() / 2]) / 2.0;
    assert!(median <= 0.03, "{apart:?}");
    assert!(
        apart.iter().filter(|&&a| a > 0.06).count() <= 2,
        "{apart:?}"
    );
    let exact = score_points(setup.truth.clone());
    assert!(exact.errors.iter().flatten().all(|&e| e.abs() < 1e-12));
    assert_eq!((exact.within_0_05, exact.within_0_1), (1.0, 1.0));
}

/// Maps scored together share their fields and read the same d_C, curve and counts as each
/// scored alone: the identity, the truth, and the truth with a third of the vertices sent to
/// their neighbours' partners; a map with unmapped vertices scores its own eligible ones.
#[test]
fn maps_scored_together_score_as_each_alone() {
    let Some(setup) = setup() else { return };
    let n = setup.mesh.input_vertices as u32;
    let identity: Vec<Option<u32>> = (0..n).map(Some).collect();
    let shifted: Vec<Option<u32>> = (0..n as usize)
        .map(|v| {
            if v % 3 == 0 {
                setup.truth[(v + 1) % n as usize].or(setup.truth[v])
            } else {
                setup.truth[v]
            }
        })
        .collect();
    let partial: Vec<Option<u32>> = setup
        .truth
        .iter()
        .enumerate()
        .map(|(v, &p)| if v % 5 == 0 { None } else { p })
        .collect();
    let maps: Vec<PredictedMap> = [identity, setup.truth.clone(), shifted, partial]
        .into_iter()
        .map(PredictedMap::Vertices)
        .collect();
    let named: Vec<(&PredictedMap, &Path)> =
        maps.iter().map(|m| (m, Path::new("map.txt"))).collect();
    let together = score_maps(&setup.mesh, &setup.truth, &named, &params(), Par::Seq).unwrap();
    assert_eq!(together.len(), maps.len());
    for (map, joint) in maps.iter().zip(&together) {
        let alone = score(
            &setup.mesh,
            &setup.truth,
            map,
            Path::new("map.txt"),
            &[],
            &params(),
            Par::Seq,
        )
        .unwrap();
        println!(
            "{MESH}: together d_C {:.6} (diameter {:.4}), alone {:.6} ({:.4})",
            joint.d_c, joint.diameter, alone.d_c, alone.diameter
        );
        assert_eq!(
            (joint.scored, joint.eligible, joint.left_out),
            (alone.scored, alone.eligible, alone.left_out)
        );
        // The same vertices' errors over a diameter from more fields (the union of the maps'
        // partners): never smaller, and here within 1 %.
        assert!(joint.diameter >= alone.diameter);
        assert!(joint.diameter <= alone.diameter * 1.01);
        assert!(
            (joint.mean_error - alone.mean_error).abs() <= 1e-12,
            "{} {}",
            joint.mean_error,
            alone.mean_error
        );
    }
    assert!(together[1].d_c.abs() < 1e-12);
    assert!(together[0].d_c > 0.15 && together[2].d_c > 0.0);
}
