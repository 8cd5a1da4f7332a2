//! Whole-chain check of local asymmetry (eq. 8, fig. 3) on a real mesh: `topology/human.off`
//! with one hand stretched, against the untouched mesh. The coarse search and GMDS find the
//! reflection; its local asymmetry, in the metric of the smallest diffusion time, must stand
//! out at the hands: nine in ten of the most asymmetric vertices there, the hands' median
//! three times the body's and four times what it is on the untouched mesh.
//!
//! Both hands, not the stretched one alone: for an involution f, eq. 8 is invariant under f
//! (substitute x' = f(y) in the maximum: asym(f(x)) = asym(x)), so a defect and its mirror
//! image light up together and nothing intrinsic says which of the two is the deformed one.
//! Runs in about 6 s on 2 cores; skips when the shared meshes are absent. With
//! `DIFFSYM_REPORT_PICTURES` naming a folder it also leaves the heat map there as PNG and PLY,
//! to look at.

use diffsym_distance::{DiffusionEmbedding, SurfacePoint};
use diffsym_gmds::{GmdsParams, Surface, extend_to_vertices, refine};
use diffsym_reporter::{LocalAsymmetry, MapImages, local_asymmetry, sample_diameter};
use diffsym_search::SymmetryKind;
use diffsym_search::coarse::{CoarseParams, coarse_symmetries};
use faer::Par;

/// Euclidean radius of the stretched region around the hand tip, in input units (the body
/// is 2 units tall).
const HAND_RADIUS: f64 = 0.16;
/// How much the hand is stretched about its centre.
const STRETCH: f64 = 1.6;

/// The tip of a hand: the vertex farthest along `side` (+1 or −1) of the mesh's middle
/// principal axis (the arm span of a standing figure).
fn hand_tip(positions: &[[f64; 3]], side: f64) -> usize {
    let n = positions.len() as f64;
    let centre: [f64; 3] = std::array::from_fn(|k| positions.iter().map(|p| p[k]).sum::<f64>() / n);
    let covariance = faer::Mat::from_fn(3, 3, |r, c| {
        positions
            .iter()
            .map(|p| (p[r] - centre[r]) * (p[c] - centre[c]))
            .sum::<f64>()
            / n
    });
    let eigen = covariance.self_adjoint_eigen(faer::Side::Lower).unwrap();
    let span = [eigen.U()[(0, 1)], eigen.U()[(1, 1)], eigen.U()[(2, 1)]];
    let along = |p: &[f64; 3]| side * (0..3).map(|k| (p[k] - centre[k]) * span[k]).sum::<f64>();
    (0..positions.len())
        .max_by(|&a, &b| along(&positions[a]).total_cmp(&along(&positions[b])))
        .unwrap()
}

/// Stretches the hand at [`hand_tip`] on `side`: vertices within [`HAND_RADIUS`] of the tip
/// move away from the region's centroid by up to [`STRETCH`], blended smoothly to nothing at
/// the rim.
fn stretch_hand(positions: &mut [[f64; 3]], side: f64) {
    let tip = hand_tip(positions, side);
    let tip_at = positions[tip];
    let distance = |p: &[f64; 3]| {
        (0..3)
            .map(|k| (p[k] - tip_at[k]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let inside: Vec<bool> = positions
        .iter()
        .map(|p| distance(p) < HAND_RADIUS)
        .collect();
    let count = inside.iter().filter(|&&i| i).count() as f64;
    let hand_centre: [f64; 3] = std::array::from_fn(|k| {
        positions
            .iter()
            .zip(&inside)
            .filter(|(_, i)| **i)
            .map(|(p, _)| p[k])
            .sum::<f64>()
            / count
    });
    for p in positions.iter_mut() {
        let r = distance(p) / HAND_RADIUS;
        if r < 1.0 {
            let blend = (1.0 - r * r).powi(2);
            let factor = 1.0 + (STRETCH - 1.0) * blend;
            for k in 0..3 {
                p[k] = hand_centre[k] + factor * (p[k] - hand_centre[k]);
            }
        }
    }
}

/// The reflection of one copy of the human and its local asymmetry on every vertex.
struct Analysed {
    distortion: f64,
    /// Nearest vertex of each vertex's image.
    image_vertex: Vec<usize>,
    asymmetry: LocalAsymmetry,
    triangles: Vec<[u32; 3]>,
    positions: Vec<[f64; 3]>,
}

/// Loads `topology/human.off`, stretches its hand on `side` when asked, and runs the chain the
/// pipeline runs: eigenbasis, coarse search (defaults), GMDS on the best reflection, the map
/// carried to every vertex, local asymmetry in the smallest time's metric.
fn analyse(path: &std::path::Path, stretch: bool) -> Analysed {
    let mut mesh = diffsym_loader::load_mesh(path).unwrap();
    if stretch {
        stretch_hand(&mut mesh.positions, 1.0);
    }
    let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
    let basis = diffsym_eigensolver::solve(&operators, &Default::default(), Par::Seq).unwrap();
    let params = CoarseParams::default();
    let coarse = coarse_symmetries(
        &mesh.positions,
        &mesh.triangles,
        &operators,
        &basis,
        &params,
        Par::Seq,
    )
    .unwrap();
    let reflection = coarse
        .result
        .symmetries
        .iter()
        .find(|s| s.kind == SymmetryKind::Reflection)
        .expect("the search finds the reflection of the human");
    let surface = Surface::new(mesh.positions.len(), &mesh.triangles);
    let samples = coarse.sampling.points.clone();
    let initial: Vec<SurfacePoint> = reflection
        .dense_map
        .iter()
        .map(|&q| surface.vertex_point(samples[q as usize]).unwrap())
        .collect();
    let embedding = DiffusionEmbedding::new(&basis, &params.diffusion).unwrap();
    let refined = refine(
        &embedding,
        &surface,
        &samples,
        &initial,
        &GmdsParams::default(),
        Par::Seq,
    )
    .unwrap();
    let vertex_images = extend_to_vertices(
        &embedding,
        &mesh.positions,
        &surface,
        &samples,
        &refined.images,
        Par::Seq,
    )
    .unwrap();
    let local = embedding.finest_scale();
    let normaliser = sample_diameter(&local, coarse.sampling.representatives());
    let asymmetry = local_asymmetry(
        &local,
        MapImages {
            triangles: &mesh.triangles,
            samples: &samples,
            sample_images: &refined.images,
            vertex_images: &vertex_images,
        },
        normaliser,
        Par::Seq,
    )
    .unwrap();
    let image_vertex = vertex_images
        .iter()
        .map(|p| {
            let corners = mesh.triangles[p.face as usize];
            let heaviest = (0..3)
                .max_by(|&a, &b| p.barycentric[a].total_cmp(&p.barycentric[b]))
                .unwrap();
            corners[heaviest] as usize
        })
        .collect();
    Analysed {
        distortion: reflection.distortion,
        image_vertex,
        asymmetry,
        triangles: mesh.triangles,
        positions: mesh.positions,
    }
}

#[test]
fn asymmetry_of_the_reflection_peaks_at_the_stretched_hand_and_its_mirror() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("skipped: shared meshes not found (set DIFFSYM_DATA)");
        return;
    };
    let path = data.join("topology/human.off");
    if !path.is_file() {
        eprintln!("skipped: {} is absent", path.display());
        return;
    }
    let clock = std::time::Instant::now();
    let original = diffsym_loader::load_mesh(&path).unwrap().positions;
    // The tips of both hands, on the untouched mesh.
    let tip = hand_tip(&original, 1.0);
    let other_tip = hand_tip(&original, -1.0);
    let distance = |a: usize, b: usize| {
        (0..3)
            .map(|k| (original[a][k] - original[b][k]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    // "At a hand": within twice the stretched radius of its tip, the hand with its wrist,
    // where the blend to the unmoved arm changes lengths the most.
    let near = |v: usize, t: usize| distance(v, t) < 2.0 * HAND_RADIUS;
    let stretched = analyse(&path, true);
    let untouched = analyse(&path, false);
    for (name, a) in [("stretched", &stretched), ("untouched", &untouched)] {
        assert!(
            near(a.image_vertex[tip], other_tip) && near(a.image_vertex[other_tip], tip),
            "{name}: the reflection swaps the hands"
        );
    }
    let n = original.len();
    let median = |values: &[f64], pick: &dyn Fn(usize) -> bool| {
        let mut picked: Vec<f64> = (0..n).filter(|&v| pick(v)).map(|v| values[v]).collect();
        picked.sort_by(f64::total_cmp);
        picked[picked.len() / 2]
    };
    let at_hands = |v: usize| near(v, tip) || near(v, other_tip);
    let mut figures = Vec::new();
    for (name, a) in [("stretched", &stretched), ("untouched", &untouched)] {
        let rms = &a.asymmetry.per_vertex_rms;
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&x, &y| rms[y].total_cmp(&rms[x]));
        let top = &order[..n / 100];
        let figure = (
            median(rms, &|v| near(v, tip)),
            median(rms, &|v| near(v, other_tip)),
            median(rms, &|v| !at_hands(v)),
            top.iter().filter(|&&v| at_hands(v)).count(),
        );
        println!(
            "{name}: reflection distortion {:.4}; L2 asymmetry median stretched-side hand {:.4}, \
             other hand {:.4}, body {:.4}; top 1 % ({} vertices): {} at the hands; eq. 8's \
             maximum: global {:.4} at vertex {}, median hands {:.4} body {:.4}",
            a.distortion,
            figure.0,
            figure.1,
            figure.2,
            top.len(),
            figure.3,
            a.asymmetry.global,
            a.asymmetry.worst_vertex,
            median(&a.asymmetry.per_vertex, &at_hands),
            median(&a.asymmetry.per_vertex, &|v| !at_hands(v)),
        );
        figures.push((figure, top.len()));
    }
    println!("both copies in {:.1} s", clock.elapsed().as_secs_f64());
    if let Some(folder) = std::env::var_os("DIFFSYM_REPORT_PICTURES") {
        let folder = std::path::PathBuf::from(folder);
        let rms = &stretched.asymmetry.per_vertex_rms;
        let peak = rms.iter().copied().fold(0.0, f64::max);
        let colours = diffsym_reporter::colour::asymmetry_colours(rms, peak);
        let caption = [format!(
            "local asymmetry (eq. 8, L2 form) of the reflection, max {peak:.4} (deep blue)"
        )];
        let image = diffsym_reporter::render::render_views(
            &stretched.positions,
            &stretched.triangles,
            &colours,
            &caption,
            &Default::default(),
        )
        .unwrap();
        diffsym_reporter::render::write_png(&folder.join("human-hand-asymmetry.png"), &image)
            .unwrap();
        diffsym_reporter::ply::write_coloured_ply(
            &folder.join("human-hand-asymmetry.ply"),
            &stretched.positions,
            &stretched.triangles,
            &colours,
            "local asymmetry of the reflection",
        )
        .unwrap();
    }
    // Measured: stretched, the L2 medians are 0.057 (stretched hand) and 0.052 (its mirror)
    // against 0.012 on the body, and all 100 of the top 1 % lie at the hands; untouched, 0.006
    // and 0.007 against 0.003, 66 of 100. Eq. 8's maximum over the samples stays flat (a few
    // worst-placed samples set it for every vertex): median 0.09 at the hands, 0.11 on the body.
    let ((hand, mirror, body, top_at_hands), top) = figures[0];
    let ((hand_before, mirror_before, _, _), _) = figures[1];
    assert!(
        top_at_hands * 10 >= top * 9,
        "{top_at_hands} of the top {top} at the hands"
    );
    for (which, value, before) in [
        ("stretched hand", hand, hand_before),
        ("its mirror", mirror, mirror_before),
    ] {
        assert!(
            value > 3.0 * body,
            "{which}: median {value} against the body's {body}"
        );
        assert!(
            value > 4.0 * before,
            "{which}: median {value} against {before} on the untouched mesh"
        );
    }
}
