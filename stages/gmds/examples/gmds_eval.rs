//! GMDS on shared meshes: the best non-identity coarse symmetry refined, with its d_C
//! (eq. 23, geodesic, over the dense samples) against the ground truth before and after.
//!
//! `cargo run --release -p diffsym-gmds --example gmds_eval -- [--dense N] [--partners P]
//! [--tolerance F] [--iterations I] [MESH...]`
//! (meshes relative to `$DIFFSYM_DATA`, default the TOSCA and SHREC'16 sets' first few).

use diffsym_distance::{DiffusionEmbedding, HeatGeodesic, HeatParams, SurfacePoint};
use diffsym_gmds::{GmdsParams, Surface, refine};
use diffsym_loader::ground_truth::SymmetryGroundTruth;
use diffsym_search::coarse::{CoarseParams, coarse_symmetries};
use faer::Par;

/// The corner of a surface point with the largest weight.
fn nearest_vertex(p: &SurfacePoint, triangles: &[[u32; 3]]) -> u32 {
    let t = triangles[p.face as usize];
    let c = (0..3)
        .max_by(|&a, &b| p.barycentric[a].total_cmp(&p.barycentric[b]))
        .unwrap();
    t[c]
}

fn main() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("no shared data: set DIFFSYM_DATA");
        std::process::exit(2);
    };
    let mut params = CoarseParams::default();
    let mut gmds = GmdsParams::default();
    let mut meshes = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--dense" => params.sampling.dense = args.next().unwrap().parse().unwrap(),
            "--partners" => gmds.partners = args.next().unwrap().parse().unwrap(),
            "--tolerance" => gmds.tolerance = args.next().unwrap().parse().unwrap(),
            "--iterations" => gmds.max_iterations = args.next().unwrap().parse().unwrap(),
            _ => meshes.push(a),
        }
    }
    if meshes.is_empty() {
        meshes = [
            "tosca/cat0.off",
            "tosca/david1.off",
            "shrec16/kid00.off",
            "shrec16/kid02.off",
        ]
        .map(String::from)
        .to_vec();
    }
    for name in meshes {
        let mesh = diffsym_loader::load_mesh(&data.join(&name)).unwrap();
        let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
        let basis = diffsym_eigensolver::solve(&operators, &Default::default(), Par::Seq).unwrap();
        let coarse = coarse_symmetries(
            &mesh.positions,
            &mesh.triangles,
            &operators,
            &basis,
            &params,
            Par::Seq,
        )
        .unwrap();
        let Some(best) = coarse.result.symmetries.get(1) else {
            println!("{name}: no non-identity symmetry");
            continue;
        };
        let surface = Surface::new(mesh.positions.len(), &mesh.triangles);
        let sources = coarse.sampling.points.clone();
        let initial: Vec<SurfacePoint> = best
            .dense_map
            .iter()
            .map(|&q| surface.vertex_point(sources[q as usize]).unwrap())
            .collect();
        let embedding = DiffusionEmbedding::new(&basis, &params.diffusion).unwrap();
        let refined = refine(&embedding, &surface, &sources, &initial, &gmds).unwrap();
        // d_C over the samples with a true partner: geodesic rows from the partners.
        let partner = SymmetryGroundTruth::read(&SymmetryGroundTruth::path_for(&data, &name))
            .unwrap()
            .on_cleaned(&mesh);
        let geodesic = HeatGeodesic::new(
            &mesh.positions,
            &mesh.triangles,
            &operators,
            &HeatParams::default(),
            Par::Seq,
        )
        .unwrap();
        let known: Vec<usize> = (0..sources.len())
            .filter(|&i| partner[sources[i] as usize].is_some())
            .collect();
        let rows = geodesic.distances(
            &known
                .iter()
                .map(|&i| partner[sources[i] as usize].unwrap())
                .collect::<Vec<_>>(),
        );
        let diameter = rows.iter().flatten().copied().fold(0.0, f64::max);
        let d_c = |images: &[SurfacePoint]| -> (f64, f64) {
            let errors: Vec<f64> = known
                .iter()
                .zip(&rows)
                .map(|(&i, row)| row[nearest_vertex(&images[i], &mesh.triangles) as usize])
                .collect();
            (
                errors.iter().sum::<f64>() / errors.len() as f64 / diameter,
                errors.iter().filter(|&&e| e <= 0.05).count() as f64 / errors.len() as f64,
            )
        };
        let (before, within_before) = d_c(&initial);
        let (after, within_after) = d_c(&refined.images);
        println!(
            "{name:<20} {} N {} d_C {before:.4} -> {after:.4}, within 0.05 sqrt(area) {within_before:.2} -> {within_after:.2}; stress {:.2e} -> {:.2e}; {} sweeps {:.2} s",
            best.kind.as_str(),
            sources.len(),
            refined.stress_before,
            refined.stress_after,
            refined.iterations,
            refined.seconds
        );
    }
}
