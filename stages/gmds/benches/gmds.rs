//! GMDS on `tosca/david1.off` (52,565 vertices) at N = 500, 1,000 and 2,000 samples, from the
//! coarse reflection the search finds, and the extension of the refined map to every vertex.
//! The targets: ≤ 2 s at N = 2,000, ≤ 5 s for the dense map of all vertices (each piece
//! of it timed alone, then all of it from the coarse map). N = 2,000
//! is also timed with the matrix products on two threads, and the search for the
//! triangulation's own reflection without a metric map.
//! `cargo bench -p diffsym-gmds --bench gmds`.

use criterion::{Criterion, criterion_group, criterion_main};
use diffsym_distance::{DiffusionEmbedding, SurfacePoint};
use diffsym_gmds::anchors::place_by_anchors;
use diffsym_gmds::{
    FUNCTIONAL_START_EIGENFUNCTIONS, GmdsParams, SpectralParams, Surface, dense_map,
    extend_to_vertices, functional_start, nearest_vertex, place_free_vertices, refine,
    snap_to_triangulation, spectral_polish, triangulation_reflection,
};
use diffsym_sampler::SamplingParams;
use diffsym_search::coarse::{CoarseParams, coarse_symmetries};
use faer::Par;

fn gmds(c: &mut Criterion) {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("skipped: no shared data (set DIFFSYM_DATA)");
        return;
    };
    let mesh = diffsym_loader::load_mesh(&data.join("tosca/david1.off")).unwrap();
    let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
    let basis = diffsym_eigensolver::solve(&operators, &Default::default(), Par::Seq).unwrap();
    let surface = Surface::new(mesh.positions.len(), &mesh.triangles);
    let mut group = c.benchmark_group("gmds");
    group.sample_size(10);
    for dense in [500, 1000, 2000] {
        let params = CoarseParams {
            sampling: SamplingParams {
                dense,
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
        let embedding = DiffusionEmbedding::new(&basis, &params.diffusion).unwrap();
        let sources = coarse.sampling.points.clone();
        let initial: Vec<SurfacePoint> = coarse.result.symmetries[1]
            .dense_map
            .iter()
            .map(|&q| surface.vertex_point(sources[q as usize]).unwrap())
            .collect();
        let gmds = GmdsParams::default();
        group.bench_function(format!("refine N={dense}"), |b| {
            b.iter(|| refine(&embedding, &surface, &sources, &initial, &gmds, Par::Seq).unwrap())
        });
        if dense == 2000 {
            // The matrix products on two threads (a `Par` budget of 2).
            group.bench_function("refine N=2000, 2 threads", |b| {
                b.iter(|| {
                    refine(
                        &embedding,
                        &surface,
                        &sources,
                        &initial,
                        &gmds,
                        Par::rayon(2),
                    )
                    .unwrap()
                })
            });
        }
        if dense == 1000 {
            let refined =
                refine(&embedding, &surface, &sources, &initial, &gmds, Par::Seq).unwrap();
            group.bench_function("every vertex from N=1000", |b| {
                b.iter(|| {
                    extend_to_vertices(
                        &embedding,
                        &mesh.positions,
                        &surface,
                        &sources,
                        &refined.images,
                        Par::Seq,
                    )
                    .unwrap()
                })
            });
            let extended: Vec<u32> = extend_to_vertices(
                &embedding,
                &mesh.positions,
                &surface,
                &sources,
                &refined.images,
                Par::Seq,
            )
            .unwrap()
            .iter()
            .map(|p| nearest_vertex(p, &mesh.triangles))
            .collect();
            let polish = || {
                spectral_polish(
                    basis.vectors.as_ref(),
                    &operators.mass,
                    &surface,
                    &sources,
                    &extended,
                    &SpectralParams::default(),
                    Par::Seq,
                )
                .unwrap()
            };
            group.bench_function("spectral polish of every vertex, N=1000", |b| {
                b.iter(polish)
            });
            let polished = polish();
            group.bench_function("snap of every vertex to the triangulation, N=1000", |b| {
                b.iter(|| snap_to_triangulation(&surface, &polished.image_vertex))
            });
            let snapped = snap_to_triangulation(&surface, &polished.image_vertex);
            group.bench_function("free vertices placed again after the snap, N=1000", |b| {
                b.iter(|| {
                    place_free_vertices(
                        basis.vectors.as_ref(),
                        &operators.mass,
                        &surface,
                        &snapped.image_vertex,
                        &snapped.snapped,
                        None,
                        &SpectralParams::default(),
                        Par::Seq,
                    )
                    .unwrap()
                })
            });
            let (placed, _) = place_free_vertices(
                basis.vectors.as_ref(),
                &operators.mass,
                &surface,
                &snapped.image_vertex,
                &snapped.snapped,
                None,
                &SpectralParams::default(),
                Par::Seq,
            )
            .unwrap();
            // The snap of david1's clean map fixes no vertex (nothing for the anchors to do);
            // those of its glued copies about half. The anchors' two cases: wide free patches
            // (a free vertex far from its anchors) and free vertices scattered among fixed ones.
            let n = mesh.positions.len();
            let wide = free_patches(&surface, n, n / 40, 14);
            let scattered: Vec<bool> = (0..n).map(|v| v % 4 == 0).collect();
            for (name, free) in [
                ("half free in 40 patches", &wide),
                ("every 4th free", &scattered),
            ] {
                let fixed: Vec<bool> = free.iter().map(|&f| !f).collect();
                group.bench_function(
                    format!("free vertices placed by their anchors, david1 {name}"),
                    |b| {
                        b.iter(|| {
                            let mut images = placed.clone();
                            place_by_anchors(&surface, &mesh.positions, &mut images, &fixed)
                        })
                    },
                );
            }
            group.bench_function("functional start after the snap, N=1000", |b| {
                b.iter(|| {
                    functional_start(
                        basis.vectors.as_ref(),
                        &operators.mass,
                        &surface,
                        &sources,
                        &snapped.image_vertex,
                        &snapped.snapped,
                        FUNCTIONAL_START_EIGENFUNCTIONS,
                        Par::Seq,
                    )
                    .unwrap()
                })
            });
            // All of it: GMDS on the samples, the extension, the polish, the snap and the
            // free vertices placed from each start.
            group.bench_function("dense map of every vertex, N=1000", |b| {
                b.iter(|| {
                    dense_map(
                        &embedding,
                        None,
                        basis.vectors.as_ref(),
                        &operators.mass,
                        &mesh.positions,
                        &surface,
                        &sources,
                        &initial,
                        &gmds,
                        Par::Seq,
                    )
                    .unwrap()
                })
            });
        }
    }
    // The triangulation's own reflection, found without a metric map: the fallback when no
    // candidate's dense map is confirmed (david1 is one such mesh).
    group.bench_function("the triangulation's own reflection", |b| {
        b.iter(|| triangulation_reflection(&surface))
    });
    group.finish();
}

/// The vertices within `rings` edges of every `stride`-th vertex of an `n`-vertex `surface`.
fn free_patches(surface: &Surface, n: usize, stride: usize, rings: usize) -> Vec<bool> {
    let mut free = vec![false; n];
    let mut front: Vec<u32> = (0..n as u32).step_by(stride.max(1)).collect();
    for &v in &front {
        free[v as usize] = true;
    }
    for _ in 0..rings {
        let mut next = Vec::new();
        for &u in &front {
            for w in surface.neighbours(u) {
                if !free[w as usize] {
                    free[w as usize] = true;
                    next.push(w);
                }
            }
        }
        front = next;
    }
    free
}

criterion_group!(benches, gmds);
criterion_main!(benches);
