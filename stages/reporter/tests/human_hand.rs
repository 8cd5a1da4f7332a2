//! Whole-chain check of local asymmetry (eq. 8, fig. 3) on a real mesh: `topology/human.off`
//! with one hand stretched. The coarse search and GMDS find the reflection; its local
//! asymmetry must stand out at the stretched hand (as fig. 3): the hand's median more than
//! twice the body's, none of the most asymmetric vertices at the other hand, and nine in ten
//! of them at the stretched hand in the L2 form. Runs in about
//! 6 s on 2 cores; skips when the shared meshes are absent. With `DIFFSYM_REPORT_PICTURES`
//! naming a folder it also leaves the heat map there as PNG and PLY, to look at.

use diffsym_distance::{DiffusionEmbedding, SurfacePoint};
use diffsym_gmds::{GmdsParams, Surface, extend_to_vertices, refine};
use diffsym_reporter::{MapImages, local_asymmetry, sample_diameter};
use diffsym_search::SymmetryKind;
use diffsym_search::coarse::{CoarseParams, coarse_symmetries};
use faer::Par;

/// Euclidean radius of the stretched region around the hand tip, in input units (the body
/// is 2 units tall).
const HAND_RADIUS: f64 = 0.16;
/// How much the hand is stretched about its centre.
const STRETCH: f64 = 1.6;

/// Stretches the hand whose tip is the vertex farthest along `side` (+1 or −1) of the
/// mesh's middle principal axis (the arm span of a standing figure): vertices within
/// [`HAND_RADIUS`] of the tip move away from the region's centroid by up to [`STRETCH`],
/// blended smoothly to nothing at the rim. Returns the tip and the moved vertices' flags.
fn stretch_hand(positions: &mut [[f64; 3]], side: f64) -> (usize, Vec<bool>) {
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
    let tip = (0..positions.len())
        .max_by(|&a, &b| along(&positions[a]).total_cmp(&along(&positions[b])))
        .unwrap();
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
    (tip, inside)
}

#[test]
fn asymmetry_of_the_reflection_peaks_at_the_stretched_hand() {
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
    let mut mesh = diffsym_loader::load_mesh(&path).unwrap();
    let original = mesh.positions.clone();
    let (tip, _) = stretch_hand(&mut mesh.positions, 1.0);
    // The other hand, found the same way on the untouched copy, for comparison.
    let (other_tip, _) = stretch_hand(&mut original.clone(), -1.0);
    // "At the hand": within twice the stretched radius of its tip, i.e. the hand with its
    // wrist, where the blend to the unmoved arm changes lengths the most (measured: the peak
    // sits there, 0.25 from the tip).
    let near = |v: usize, t: usize| {
        (0..3)
            .map(|k| (original[v][k] - original[t][k]).powi(2))
            .sum::<f64>()
            .sqrt()
            < 2.0 * HAND_RADIUS
    };
    let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
    let basis = diffsym_eigensolver::solve(&operators, &Default::default(), Par::Seq).unwrap();
    // The search's enumerated maps only. With the sign-flip seeds its best reflection is a
    // different map (distortion 0.066 against 0.135) whose eq. 8 asymmetry is flat over the
    // body and the stretched hand alike (median 0.022 both, global peak 0.17 elsewhere):
    // whether that map leaves the hands unswapped or eq. 8 misses a stretch under a good
    // map is open (README, "Pictures").
    let params = CoarseParams {
        sign_flips: diffsym_search::spectral::SignFlipParams {
            kept: 0,
            ..Default::default()
        },
        ..Default::default()
    };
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
        .expect("the search finds the reflection of the stretched human");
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
    // The refined map carried to every vertex, as the pipeline does.
    let vertex_images = extend_to_vertices(
        &embedding,
        &mesh.positions,
        &surface,
        &samples,
        &refined.images,
        Par::Seq,
    )
    .unwrap();
    let normaliser = sample_diameter(&embedding, coarse.sampling.representatives());
    let asymmetry_clock = std::time::Instant::now();
    let asymmetry = local_asymmetry(
        &embedding,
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
    let asymmetry_seconds = asymmetry_clock.elapsed().as_secs_f64();
    let n = mesh.positions.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| asymmetry.per_vertex[b].total_cmp(&asymmetry.per_vertex[a]));
    let top = &order[..n / 100];
    let in_stretched = top.iter().filter(|&&v| near(v, tip)).count();
    let in_other = top.iter().filter(|&&v| near(v, other_tip)).count();
    let median = |pick: &dyn Fn(usize) -> bool| {
        let mut values: Vec<f64> = (0..n)
            .filter(|&v| pick(v))
            .map(|v| asymmetry.per_vertex[v])
            .collect();
        values.sort_by(f64::total_cmp);
        values[values.len() / 2]
    };
    let hand_median = median(&|v| near(v, tip));
    let body_median = median(&|v| !near(v, tip) && !near(v, other_tip));
    println!(
        "human, right hand stretched {STRETCH}x within {HAND_RADIUS}: reflection distortion {:.4}, \
         {} samples; global asymmetry {:.4} at vertex {} (stretched hand: {}); top 1 % ({} vertices): \
         {in_stretched} in the stretched hand, {in_other} in the other; median asymmetry hand {:.4} \
         vs body {:.4}; eq. 8 took {asymmetry_seconds:.3} s, the whole test {:.1} s",
        reflection.distortion,
        samples.len(),
        asymmetry.global,
        asymmetry.worst_vertex,
        near(asymmetry.worst_vertex as usize, tip),
        top.len(),
        hand_median,
        body_median,
        clock.elapsed().as_secs_f64()
    );
    let mut by_rms: Vec<usize> = (0..n).collect();
    by_rms.sort_by(|&a, &b| asymmetry.per_vertex_rms[b].total_cmp(&asymmetry.per_vertex_rms[a]));
    let rms_in_stretched = by_rms[..top.len()]
        .iter()
        .filter(|&&v| near(v, tip))
        .count();
    println!("L2 form: {rms_in_stretched} of the top 1 % in the stretched hand");
    if let Some(folder) = std::env::var_os("DIFFSYM_REPORT_PICTURES") {
        let folder = std::path::PathBuf::from(folder);
        let colours =
            diffsym_reporter::colour::asymmetry_colours(&asymmetry.per_vertex, asymmetry.global);
        let caption = [format!(
            "local asymmetry (eq. 8) of the reflection, max {:.4} (deep blue)",
            asymmetry.global
        )];
        let image = diffsym_reporter::render::render_views(
            &mesh.positions,
            &mesh.triangles,
            &colours,
            &caption,
            &Default::default(),
        )
        .unwrap();
        diffsym_reporter::render::write_png(&folder.join("human-hand-asymmetry.png"), &image)
            .unwrap();
        diffsym_reporter::ply::write_coloured_ply(
            &folder.join("human-hand-asymmetry.ply"),
            &mesh.positions,
            &mesh.triangles,
            &colours,
            "local asymmetry of the reflection",
        )
        .unwrap();
    }
    // Measured with the pipeline's dense map (coarse-to-fine GMDS, every vertex placed by
    // `extend_to_vertices`): the hand's median 0.331 against 0.120 on the body; of the 100 most
    // asymmetric vertices 22 at the stretched hand and none at the other (eq. 8's maximum also
    // rises wherever a few samples are placed badly: the global peak, 0.49, lies elsewhere),
    // 95 of 100 in the L2 form. Unstretched, the hand's median is close to the body's.
    assert!(
        hand_median > 2.0 * body_median,
        "hand median {hand_median} against body {body_median}"
    );
    assert!(
        in_other == 0,
        "{in_other} of the {} most asymmetric vertices at the unstretched hand",
        top.len()
    );
    assert!(
        rms_in_stretched >= top.len() * 9 / 10,
        "L2 form: {rms_in_stretched} of the top {} at the stretched hand",
        top.len()
    );
}
