//! GMDS on the demo figure, whose mirror map is known exactly: the refined reflection lands
//! nearer the true mirror images than the coarse map it starts from, lowers the stress, and
//! keeps every point on the surface.

use diffsym_distance::{
    CacheParams, DiffusionEmbedding, DistanceCache, HeatGeodesic, HeatParams, SurfacePoint,
};
use diffsym_gmds::{
    GeodesicSamples, GmdsParams, Refined, StressNorm, Surface, extend_to_vertices,
    involution_fraction, nearest_vertex, refine, refine_geodesic,
};
use diffsym_sampler::SamplingParams;
use diffsym_search::SymmetryKind;
use diffsym_search::coarse::{CoarseParams, coarse_symmetries};
use faer::Par;

struct Setup {
    positions: Vec<[f64; 3]>,
    mirror: Vec<u32>,
    surface: Surface,
    embedding: DiffusionEmbedding,
    eigenvectors: faer::Mat<f64>,
    mass: Vec<f64>,
    sources: Vec<u32>,
    coarse_images: Vec<SurfacePoint>,
    cell_area: Vec<f64>,
    area: f64,
}

fn setup() -> Setup {
    let ((positions, triangles), mirror) = diffsym_loader::procedural::demo_figure(4);
    let operators = diffsym_laplacian::assemble(&positions, &triangles).unwrap();
    let basis = diffsym_eigensolver::solve(
        &operators,
        &diffsym_eigensolver::EigenParams {
            count: 60,
            ..Default::default()
        },
        Par::Seq,
    )
    .unwrap();
    let params = CoarseParams {
        sampling: SamplingParams {
            dense: 400,
            ..Default::default()
        },
        ..Default::default()
    };
    let coarse = coarse_symmetries(
        &positions,
        &triangles,
        &operators,
        &basis,
        &params,
        Par::Seq,
    )
    .unwrap();
    let best = &coarse.result.symmetries[1];
    assert_eq!(best.kind, SymmetryKind::Reflection);
    let surface = Surface::new(positions.len(), &triangles);
    let sources = coarse.sampling.points.clone();
    let coarse_images = best
        .dense_map
        .iter()
        .map(|&q| surface.vertex_point(sources[q as usize]).unwrap())
        .collect();
    let embedding = DiffusionEmbedding::new(&basis, &params.diffusion).unwrap();
    Setup {
        positions,
        mirror,
        surface,
        embedding,
        eigenvectors: basis.vectors.clone(),
        mass: operators.mass.clone(),
        sources,
        coarse_images,
        cell_area: coarse.sampling.cell_area.clone(),
        area: operators.input_area,
    }
}

/// The samples' images under a vertex map, as surface points.
fn sample_images(s: &Setup, image: impl Fn(u32) -> u32) -> Vec<SurfacePoint> {
    s.sources
        .iter()
        .map(|&v| s.surface.vertex_point(image(v)).unwrap())
        .collect()
}

/// Mean Euclidean distance from each sample's image to its exact mirror image, over √area.
fn mirror_error(s: &Setup, images: &[SurfacePoint]) -> f64 {
    point_error(s, &s.sources, images)
}

/// Mean Euclidean distance from the images of `vertices` to their exact mirror images, over
/// √area.
fn point_error(s: &Setup, vertices: &[u32], images: &[SurfacePoint]) -> f64 {
    let total: f64 = vertices
        .iter()
        .zip(images)
        .map(|(&v, p)| {
            let t = s.surface.triangles()[p.face as usize];
            let x: [f64; 3] = std::array::from_fn(|k| {
                t.iter()
                    .zip(&p.barycentric)
                    .map(|(c, w)| w * s.positions[*c as usize][k])
                    .sum()
            });
            let m = s.positions[s.mirror[v as usize] as usize];
            ((x[0] - m[0]).powi(2) + (x[1] - m[1]).powi(2) + (x[2] - m[2]).powi(2)).sqrt()
        })
        .sum();
    total / vertices.len() as f64 / s.area.sqrt()
}

/// The mirror error of the coarse images and of `refined`'s (checked on the surface),
/// printed with the refinement's figures.
fn mirror_errors(s: &Setup, refined: &Refined, metric: &str) -> (f64, f64) {
    on_surface(s, &refined.images);
    let before = mirror_error(s, &s.coarse_images);
    let after = mirror_error(s, &refined.images);
    eprintln!(
        "{metric}: mirror error {before:.4} -> {after:.4} sqrt(area); stress {:.3e} -> {:.3e}; max {:.4} -> {:.4}; {} sweeps, {:.2} s",
        refined.stress_before,
        refined.stress_after,
        refined.max_before,
        refined.max_after,
        refined.iterations,
        refined.seconds
    );
    (before, after)
}

/// GMDS on the setup's samples from `initial`.
fn refine_from(
    s: &Setup,
    initial: &[SurfacePoint],
    params: &GmdsParams,
) -> Result<diffsym_gmds::Refined, diffsym_gmds::GmdsError> {
    refine(
        &s.embedding,
        &s.surface,
        &s.sources,
        initial,
        params,
        Par::Seq,
    )
}

fn on_surface(s: &Setup, images: &[SurfacePoint]) {
    for p in images {
        assert!((p.face as usize) < s.surface.triangles().len());
        assert!(
            p.barycentric.iter().all(|b| b.is_finite() && *b >= 0.0),
            "{p:?}"
        );
        assert!(
            (p.barycentric.iter().sum::<f64>() - 1.0).abs() < 1e-9,
            "{p:?}"
        );
    }
}

#[test]
fn gmds_moves_the_coarse_reflection_towards_the_true_mirror() {
    let s = setup();
    let refined = refine_from(&s, &s.coarse_images, &GmdsParams::default()).unwrap();
    let (before, after) = mirror_errors(&s, &refined, "diffusion");
    // Measured: 0.021 → 0.0010 √area, stress 1.2e-3 → 1.4e-5 (the search's first is a
    // sign-flip seed; from the enumerated reflection it was 0.024 → 0.0002, stress 1.9e-7:
    // the exact mirror has zero stress, the figure being symmetric to rounding).
    assert!(refined.stress_after < 0.05 * refined.stress_before);
    assert!(after < 0.1 * before, "{before} -> {after}");
    assert!(after < 0.002, "{after}");
    assert!(refined.iterations >= 1 && refined.iterations <= GmdsParams::default().max_iterations);
}

/// GMDS in the geodesic metric on the setup's samples from `initial`: its heat-method
/// geodesics, the samples' distances as targets.
fn refine_geodesic_from(s: &Setup, initial: &[SurfacePoint], params: &GmdsParams) -> Refined {
    let triangles = s.surface.triangles();
    let operators = diffsym_laplacian::assemble(&s.positions, triangles).unwrap();
    let heat = || {
        HeatGeodesic::new(
            &s.positions,
            triangles,
            &operators,
            &HeatParams::default(),
            Par::Seq,
        )
        .unwrap()
    };
    // The targets as the pipeline makes them (symmetrised rows of the samples).
    let targets = DistanceCache::geodesic(heat(), &CacheParams::default()).matrix(&s.sources);
    let heat = heat();
    let geodesic = GeodesicSamples {
        heat: &heat,
        targets: &targets,
    };
    refine_geodesic(geodesic, &s.surface, &s.sources, initial, params).unwrap()
}

#[test]
fn geodesic_gmds_moves_the_coarse_reflection_towards_the_true_mirror() {
    let s = setup();
    let refined = refine_geodesic_from(&s, &s.coarse_images, &GmdsParams::default());
    let (before, after) = mirror_errors(&s, &refined, "geodesic");
    // Measured: 0.021 → 0.0037 √area, stress 2.7e-3 → 1.5e-4, 17 sweeps (the diffusion
    // metric's exact interpolation gets 0.0010; corner distances interpolate bilinearly).
    assert!(refined.stress_after < 0.1 * refined.stress_before);
    assert!(after < 0.25 * before, "{before} -> {after}");
    let linf = refine_geodesic_from(
        &s,
        &s.coarse_images,
        &GmdsParams {
            norm: StressNorm::Linf,
            ..Default::default()
        },
    );
    on_surface(&s, &linf.images);
    eprintln!(
        "geodesic L-inf: max {:.4} -> {:.4}",
        linf.max_before, linf.max_after
    );
    assert!(linf.max_after <= refined.max_after + 1e-12);
}

#[test]
fn an_exact_isometry_is_a_fixed_point() {
    let s = setup();
    let identity = sample_images(&s, |v| v);
    let refined = refine_from(&s, &identity, &GmdsParams::default()).unwrap();
    assert!(refined.stress_before < 1e-24, "{}", refined.stress_before);
    assert!(refined.stress_after <= refined.stress_before);
    assert_eq!(
        mirror_error(&s, &identity),
        mirror_error(&s, &refined.images)
    );
}

#[test]
fn the_linf_form_never_raises_the_largest_residual() {
    let s = setup();
    let l2 = refine_from(&s, &s.coarse_images, &GmdsParams::default()).unwrap();
    let linf = refine_from(
        &s,
        &s.coarse_images,
        &GmdsParams {
            norm: StressNorm::Linf,
            ..Default::default()
        },
    )
    .unwrap();
    on_surface(&s, &linf.images);
    eprintln!(
        "max residual: L2 {:.4}, Linf {:.4}",
        l2.max_after, linf.max_after
    );
    assert!(
        linf.max_after <= l2.max_after,
        "{} vs {}",
        linf.max_after,
        l2.max_after
    );
    assert!(linf.stress_after < 0.05 * linf.stress_before);
}

#[test]
fn mismatched_inputs_are_errors() {
    let s = setup();
    let err = refine_from(&s, &s.coarse_images[1..], &GmdsParams::default()).unwrap_err();
    assert!(err.to_string().contains("initial images"), "{err}");
}

#[test]
fn the_refined_map_extends_to_every_vertex_near_the_true_mirror() {
    let s = setup();
    let refined = refine_from(&s, &s.coarse_images, &GmdsParams::default()).unwrap();
    let clock = std::time::Instant::now();
    let all = extend_to_vertices(
        &s.embedding,
        &s.positions,
        &s.surface,
        &s.sources,
        &refined.images,
        Par::Seq,
    )
    .unwrap();
    let seconds = clock.elapsed().as_secs_f64();
    assert_eq!(all.len(), s.positions.len());
    on_surface(&s, &all);
    let vertices: Vec<u32> = (0..s.positions.len() as u32).collect();
    let error = point_error(&s, &vertices, &all);
    let image_vertex: Vec<u32> = all
        .iter()
        .map(|p| nearest_vertex(p, s.surface.triangles()))
        .collect();
    let involution = involution_fraction(&s.surface, &image_vertex);
    let exact = image_vertex
        .iter()
        .enumerate()
        .filter(|&(v, &w)| s.mirror[v] == w)
        .count() as f64
        / vertices.len() as f64;
    eprintln!(
        "{} vertices: mirror error {error:.4} sqrt(area), nearest vertex exact {exact:.3}, involution {involution:.3}, {seconds:.2} s",
        vertices.len()
    );
    // Measured: 0.0002 √area, every nearest vertex the exact mirror, involution 1.000.
    assert!(error < 0.001, "{error}");
    assert!(exact > 0.99, "{exact}");
    assert!(involution > 0.99, "{involution}");
}

#[test]
fn the_spectral_polish_pulls_a_half_wrong_map_back_to_the_mirror() {
    let s = setup();
    let n = s.positions.len();
    // The exact mirror, except that every tenth vertex is sent to itself.
    let damaged: Vec<u32> = (0..n as u32)
        .map(|v| if v % 10 == 0 { v } else { s.mirror[v as usize] })
        .collect();
    let polished = diffsym_gmds::spectral_polish(
        s.eigenvectors.as_ref(),
        &s.mass,
        &s.surface,
        &s.sources,
        &damaged,
        &Default::default(),
        Par::Seq,
    )
    .unwrap();
    assert_eq!(polished.vertices.len(), n);
    on_surface(&s, &polished.vertices);
    let exact = |map: &[u32]| {
        map.iter()
            .enumerate()
            .filter(|&(v, &w)| s.mirror[v] == w)
            .count() as f64
            / n as f64
    };
    let vertices: Vec<u32> = (0..n as u32).collect();
    let error = point_error(&s, &vertices, &polished.vertices);
    eprintln!(
        "polish: exact {:.3} -> {:.3}, mirror error {error:.4} sqrt(area), {} rounds, {:.2} s",
        exact(&damaged),
        exact(&polished.image_vertex),
        polished.rounds,
        polished.seconds
    );
    // Measured: 0.900 -> 1.000 exact, error 0.0000 √area.
    assert!(exact(&polished.image_vertex) > 0.99);
    assert!(error < 0.001, "{error}");
    // The mirror itself is a fixed point.
    let again = diffsym_gmds::spectral_polish(
        s.eigenvectors.as_ref(),
        &s.mass,
        &s.surface,
        &s.sources,
        &s.mirror,
        &Default::default(),
        Par::Seq,
    )
    .unwrap();
    assert!(exact(&again.image_vertex) > 0.99);
}

#[test]
fn free_vertices_are_placed_again_from_the_exact_fixed_ones() {
    let s = setup();
    let n = s.positions.len();
    // Two vertices in three exact and fixed (a snap's output); the third, free, an edge
    // off: sent to a neighbour of its mirror image, as a metric map is.
    let fixed: Vec<bool> = (0..n).map(|v| v % 3 != 0).collect();
    let damaged: Vec<u32> = (0..n)
        .map(|v| {
            let w = s.mirror[v];
            if fixed[v] {
                w
            } else {
                s.surface.neighbours(w).next().unwrap_or(w)
            }
        })
        .collect();
    let exact_before = (0..n)
        .filter(|&v| !fixed[v] && damaged[v] == s.mirror[v])
        .count();
    assert_eq!(exact_before, 0);
    let (images, points) = diffsym_gmds::place_free_vertices(
        s.eigenvectors.as_ref(),
        &s.mass,
        &s.surface,
        &damaged,
        &fixed,
        None,
        &Default::default(),
        Par::Seq,
    )
    .unwrap();
    assert_eq!(points.len(), n);
    on_surface(&s, &points);
    for v in (0..n).filter(|&v| fixed[v]) {
        assert_eq!(images[v], damaged[v], "fixed vertex {v} moved");
    }
    let free: Vec<usize> = (0..n).filter(|&v| !fixed[v]).collect();
    let exact =
        free.iter().filter(|&&v| images[v] == s.mirror[v]).count() as f64 / free.len() as f64;
    let vertices: Vec<u32> = (0..n as u32).collect();
    let error = point_error(&s, &vertices, &points);
    eprintln!("free vertices: exact 0.000 -> {exact:.3}, mirror error {error:.4} sqrt(area)");
    // Measured: 0.000 -> 1.000 exact, error 0.0000 √area.
    assert!(exact > 0.99, "{exact} of the free vertices exact");
    assert!(error < 0.001, "{error}");
    // Inputs of the wrong size are errors, not panics.
    assert!(
        diffsym_gmds::place_free_vertices(
            s.eigenvectors.as_ref(),
            &s.mass,
            &s.surface,
            &damaged,
            &fixed[..n - 1],
            None,
            &Default::default(),
            Par::Seq,
        )
        .is_err()
    );
}

#[test]
fn the_spectral_polish_rejects_inputs_that_do_not_fit() {
    let s = setup();
    let n = s.positions.len();
    let identity: Vec<u32> = (0..n as u32).collect();
    let short = &identity[..n - 1];
    assert!(
        diffsym_gmds::spectral_polish(
            s.eigenvectors.as_ref(),
            &s.mass,
            &s.surface,
            &s.sources,
            short,
            &Default::default(),
            Par::Seq
        )
        .is_err()
    );
    let outside = vec![n as u32; n];
    assert!(
        diffsym_gmds::spectral_polish(
            s.eigenvectors.as_ref(),
            &s.mass,
            &s.surface,
            &s.sources,
            &outside,
            &Default::default(),
            Par::Seq
        )
        .is_err()
    );
    // Fewer samples than eigenfunctions cannot fit a functional map.
    assert!(
        diffsym_gmds::spectral_polish(
            s.eigenvectors.as_ref(),
            &s.mass,
            &s.surface,
            &s.sources[..10],
            &identity,
            &Default::default(),
            Par::Seq
        )
        .is_err()
    );
}

/// The mirror on one side of the mirror plane, the identity on the other: a fold, as a
/// partial swap of limbs is.
fn half_mirror(s: &Setup) -> Vec<u32> {
    let n = s.positions.len();
    let spread = |c: usize| {
        (0..n)
            .map(|v| (s.positions[v][c] - s.positions[s.mirror[v] as usize][c]).abs())
            .sum::<f64>()
    };
    let axis = (0..3)
        .max_by(|&a, &b| spread(a).total_cmp(&spread(b)))
        .unwrap();
    (0..n as u32)
        .map(|v| {
            let w = s.mirror[v as usize];
            if s.positions[v as usize][axis] > s.positions[w as usize][axis] {
                w
            } else {
                v
            }
        })
        .collect()
}

#[test]
fn the_functional_residual_tells_the_mirror_from_a_fold() {
    let s = setup();
    let residual = |map: &[u32]| {
        let images: Vec<u32> = s.sources.iter().map(|&v| map[v as usize]).collect();
        diffsym_search::spectral::functional_residual(
            s.eigenvectors.as_ref(),
            &s.sources,
            &images,
            &s.cell_area,
            diffsym_search::spectral::RESIDUAL_EIGENFUNCTIONS,
        )
        .unwrap()
    };
    let identity: Vec<u32> = (0..s.positions.len() as u32).collect();
    let (id, mirror, fold) = (
        residual(&identity),
        residual(&s.mirror),
        residual(&half_mirror(&s)),
    );
    eprintln!("functional residual: identity {id:.2e}, mirror {mirror:.2e}, fold {fold:.3}");
    // Measured: identity and mirror 0 to rounding (the figure is exactly symmetric), fold
    // 0.53.
    assert!(id < 1e-12, "{id}");
    assert!(mirror < 1e-8, "{mirror}");
    assert!(fold > 0.2, "{fold}");
    // Inputs that do not fit are errors.
    let call = |points: &[u32], images: &[u32], weights: &[f64], size: usize| {
        diffsym_search::spectral::functional_residual(
            s.eigenvectors.as_ref(),
            points,
            images,
            weights,
            size,
        )
    };
    assert!(call(&s.sources, &s.sources[1..], &s.cell_area, 20).is_err());
    assert!(call(&s.sources, &s.sources, &s.cell_area[1..], 20).is_err());
    let outside = vec![s.positions.len() as u32; s.sources.len()];
    assert!(call(&s.sources, &outside, &s.cell_area, 20).is_err());
    assert!(call(&s.sources, &s.sources, &s.cell_area, 0).is_err());
    assert!(call(&[], &[], &[], 20).is_err());
}

#[test]
fn screening_scores_the_coarse_reflection_above_a_fold() {
    let s = setup();
    let screen = |initial: &[SurfacePoint]| {
        diffsym_gmds::screen(
            &s.embedding,
            s.eigenvectors.as_ref(),
            &s.surface,
            &s.sources,
            &s.cell_area,
            initial,
            &GmdsParams::default(),
            Par::Seq,
        )
        .unwrap()
    };
    let reflection = screen(&s.coarse_images);
    let fold_map = half_mirror(&s);
    let fold_images = sample_images(&s, |v| fold_map[v as usize]);
    let fold = screen(&fold_images);
    eprintln!(
        "screened: reflection {:.4} ({:.2} s), fold {:.4} ({:.2} s); mirror error {:.4} sqrt(area)",
        reflection.functional_residual,
        reflection.seconds,
        fold.functional_residual,
        fold.seconds,
        mirror_error(&s, &reflection.images)
    );
    assert_eq!(reflection.images.len(), s.sources.len());
    on_surface(&s, &reflection.images);
    // Measured: reflection below 1e-4, fold 0.60; the screened reflection is already
    // 0.0003·√area from the mirror.
    assert!(reflection.functional_residual < 1e-3);
    assert!(fold.functional_residual > 0.2);
    assert!(mirror_error(&s, &reflection.images) < mirror_error(&s, &s.coarse_images));
}

#[test]
fn the_selection_doubles_only_when_no_dense_map_is_confirmed() {
    let s = setup();
    // A wrong candidate GMDS cannot repair: the identity, a fixed point of the stress whose
    // functional residual (0) is lower than the reflection's, and which the snap refuses.
    let identity = sample_images(&s, |v| v);
    let data = diffsym_gmds::MeshData {
        embedding: &s.embedding,
        geodesic: None,
        eigenvectors: s.eigenvectors.as_ref(),
        mass: &s.mass,
        positions: &s.positions,
        surface: &s.surface,
        sources: &s.sources,
        cell_area: &s.cell_area,
    };
    let one = diffsym_gmds::Selection {
        refine: 1,
        screen: 1,
    };
    let choose = |candidates: &[(usize, Vec<SurfacePoint>)]| {
        diffsym_gmds::choose_dense_maps(data, candidates, one, &GmdsParams::default(), Par::Seq)
            .unwrap()
    };
    let reflection = s.coarse_images.clone();
    // The reflection first: its dense map is confirmed, nothing more is screened or refined.
    let chosen = choose(&[(1, reflection.clone()), (2, identity.clone())]);
    let ids = |c: &diffsym_gmds::Chosen| c.maps.iter().map(|(id, _)| *id).collect::<Vec<_>>();
    let snapped: Vec<f64> = chosen.maps.iter().map(|(_, m)| m.snapped).collect();
    eprintln!(
        "reflection first: refined {:?}, snapped {snapped:.2?}",
        ids(&chosen)
    );
    assert_eq!(ids(&chosen), [1]);
    assert_eq!(chosen.residuals.len(), 1);
    assert!(diffsym_gmds::choice::confirmed(&chosen.maps[0].1));
    // The identity first: its dense map is not confirmed, so the selection doubles, finds the
    // reflection and puts it first, ahead of the identity's lower residual.
    let chosen = choose(&[(1, identity), (2, reflection)]);
    let snapped: Vec<f64> = chosen.maps.iter().map(|(_, m)| m.snapped).collect();
    eprintln!(
        "identity first: refined {:?}, snapped {snapped:.2?}",
        ids(&chosen)
    );
    assert_eq!(ids(&chosen), [2, 1]);
    assert_eq!(chosen.residuals.len(), 2);
    assert!(!diffsym_gmds::choice::confirmed(&chosen.maps[1].1));
    // Nothing to refine: nothing screened.
    let none = diffsym_gmds::Selection {
        refine: 0,
        screen: 4,
    };
    let empty = diffsym_gmds::choose_dense_maps(
        data,
        &[(1, s.coarse_images.clone())],
        none,
        &GmdsParams::default(),
        Par::Seq,
    )
    .unwrap();
    assert!(empty.maps.is_empty() && empty.residuals.is_empty());
}

/// The mirror image of every `fixed` vertex, and every other vertex on itself.
fn stranded(s: &Setup, fixed: &[bool]) -> Vec<u32> {
    (0..s.positions.len())
        .map(|v| if fixed[v] { s.mirror[v] } else { v as u32 })
        .collect()
}

/// [`diffsym_gmds::place_free_vertices`] on the figure with the default parameters.
fn place_free(
    s: &Setup,
    images: &[u32],
    fixed: &[bool],
    start: Option<&[u32]>,
) -> Result<(Vec<u32>, Vec<SurfacePoint>), diffsym_gmds::GmdsError> {
    diffsym_gmds::place_free_vertices(
        s.eigenvectors.as_ref(),
        &s.mass,
        &s.surface,
        images,
        fixed,
        start,
        &Default::default(),
        Par::Seq,
    )
}

/// The fraction of the vertices not `fixed` whose image is their mirror image.
fn exact_free(s: &Setup, fixed: &[bool], images: &[u32]) -> f64 {
    let free: Vec<usize> = (0..s.positions.len()).filter(|&v| !fixed[v]).collect();
    free.iter().filter(|&&v| images[v] == s.mirror[v]).count() as f64 / free.len() as f64
}

/// Fixed flags with a whole region free (the quarter of the figure nearest the vertex
/// farthest from its mirror image), as a glued contact leaves a limb.
fn region_free(s: &Setup) -> Vec<bool> {
    let n = s.positions.len();
    let distance = |a: usize, b: usize| {
        let (p, q) = (s.positions[a], s.positions[b]);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let far = (0..n)
        .max_by(|&a, &b| {
            distance(a, s.mirror[a] as usize).total_cmp(&distance(b, s.mirror[b] as usize))
        })
        .unwrap();
    let mut by_distance: Vec<usize> = (0..n).collect();
    by_distance.sort_by(|&a, &b| distance(a, far).total_cmp(&distance(b, far)));
    let mut fixed = vec![true; n];
    for &v in &by_distance[..n / 4] {
        fixed[v] = false;
    }
    fixed
}

#[test]
fn the_neighbours_images_carry_the_fixed_part_to_scattered_free_vertices() {
    let s = setup();
    let n = s.positions.len();
    // Fixed as before; each free vertex starts where it is, far from its mirror image, but
    // its fixed neighbours' images lie beside its own.
    let fixed: Vec<bool> = (0..n).map(|v| v % 3 != 0).collect();
    let stranded = stranded(&s, &fixed);
    let exact = exact_free(
        &s,
        &fixed,
        &place_free(&s, &stranded, &fixed, None).unwrap().0,
    );
    eprintln!("scattered free vertices exact from their own starts: {exact:.3}");
    // Measured: 1.000 (0.356 when each walked from its own image only).
    assert!(exact > 0.99, "{exact}");
}

#[test]
fn the_polish_from_the_neighbours_images_mends_a_region_left_on_itself() {
    let s = setup();
    let n = s.positions.len();
    // No vertex fixed: the mirror, but a whole region left on itself.
    let region = region_free(&s);
    let stranded = stranded(&s, &region);
    let exact_in_region = |images: &[u32]| exact_free(&s, &region, images);
    let polish = |images: &[u32], rounds: usize| {
        diffsym_gmds::polish_from_neighbours(
            s.eigenvectors.as_ref(),
            &s.mass,
            &s.surface,
            images,
            rounds,
            Par::Seq,
        )
    };
    let mended = polish(&stranded, diffsym_gmds::NEIGHBOUR_ROUNDS).unwrap();
    assert_eq!(mended.vertices.len(), n);
    on_surface(&s, &mended.vertices);
    let after = exact_in_region(&mended.image_vertex);
    let vertices: Vec<u32> = (0..n as u32).collect();
    let error = point_error(&s, &vertices, &mended.vertices);
    eprintln!(
        "region exact from the neighbours' images {after:.3}; mirror error {error:.4} sqrt(area)"
    );
    // Measured: 1.000 (the spectral polish, refitting on the samples from a small basis up,
    // 1.000 too on this smooth figure; on meshes the walks from the neighbours' images gain
    // most, README section "GMDS refinement and dense maps").
    assert!(after > 0.99, "{after}");
    assert!(error < 0.001, "{error}");
    // The mirror is a fixed point, and a map of the wrong size is an error, not a panic.
    let again = polish(&s.mirror, 2).unwrap();
    assert_eq!(again.image_vertex, s.mirror);
    assert!(polish(&s.mirror[..n - 1], 2).is_err());
}

#[test]
fn a_second_start_places_free_vertices_that_their_own_starts_cannot_reach() {
    let s = setup();
    let n = s.positions.len();
    // A whole region free and left on itself; the second start (another map) sends it right.
    let fixed = region_free(&s);
    let stranded = stranded(&s, &fixed);
    let place = |second: Option<&[u32]>| place_free(&s, &stranded, &fixed, second);
    let exact = |images: &[u32]| exact_free(&s, &fixed, images);
    let own = exact(&place(None).unwrap().0);
    let second = exact(&place(Some(&s.mirror)).unwrap().0);
    eprintln!("region vertices exact: from their own starts {own:.3}, from the second {second:.3}");
    // Measured: 0.547 from their own starts, 1.000 from the second.
    assert!(own < 0.9, "{own}");
    assert!(second > 0.99, "{second}");
    // A second start of the wrong length is an error, not a panic.
    assert!(place(Some(&s.mirror[..n - 1])).is_err());
}

#[test]
fn a_functional_start_carries_the_fixed_part_into_a_region_left_on_itself() {
    let s = setup();
    let n = s.positions.len();
    // A whole region free and left on itself: a map wrong there by a reflection, exact
    // everywhere else.
    let fixed = region_free(&s);
    let stranded = stranded(&s, &fixed);
    let exact = |images: &[u32]| exact_free(&s, &fixed, images);
    let place = |start: Option<&[u32]>| place_free(&s, &stranded, &fixed, start).unwrap().0;
    let start = |size: usize| {
        diffsym_gmds::functional_start(
            s.eigenvectors.as_ref(),
            &s.mass,
            &s.surface,
            &s.sources,
            &stranded,
            &fixed,
            size,
            Par::Seq,
        )
    };
    let functional = start(diffsym_gmds::FUNCTIONAL_START_EIGENFUNCTIONS)
        .unwrap()
        .expect("a quarter free and the rest fixed is enough to fit");
    let own = exact(&place(None));
    let started = exact(&functional);
    let placed = exact(&place(Some(&functional)));
    eprintln!(
        "region vertices exact: from their own images {own:.3}; the functional start {started:.3}, placed from it {placed:.3}"
    );
    // Measured: 0.880 from their own images (each of the three rounds, their neighbours'
    // images carry the rim a band further inwards: 0.547 after two), 0.998 the functional
    // start, 1.000 placed from it.
    assert!(own < 0.93, "{own}");
    assert!(placed > 0.99, "{placed}");
    // The fixed vertices keep their images.
    assert!(
        (0..n)
            .filter(|&v| fixed[v])
            .all(|v| functional[v] == stranded[v])
    );
    // Images outside the mesh are an error, not a panic.
    let mut outside = stranded.clone();
    outside[0] = n as u32;
    assert!(
        diffsym_gmds::functional_start(
            s.eigenvectors.as_ref(),
            &s.mass,
            &s.surface,
            &s.sources,
            &outside,
            &fixed,
            diffsym_gmds::FUNCTIONAL_START_EIGENFUNCTIONS,
            Par::Seq,
        )
        .is_err()
    );
}
