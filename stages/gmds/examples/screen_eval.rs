//! The evidence for GMDS's screening (README, "GMDS refinement and dense maps"): on each
//! shared mesh, every one of the search's best non-identity symmetries is screened
//! ([`diffsym_gmds::screen`]) and also refined in full, and its functional residual is
//! printed beside the d_C (eq. 23, geodesic, over about 500 strided vertices) of its dense
//! map; then, over the TOSCA meshes and over the kids, the median d_C of the map the search
//! ranks first, of the one the screen chooses, and of the best one (known only from the truth).
//!
//! `cargo run --release -p diffsym-gmds --example screen_eval -- [--screen N] [--flips N]
//! [--flip-eigenfunctions M] [MESH...]`

#[path = "../tests/support/mod.rs"]
mod support;

use diffsym_distance::{DiffusionEmbedding, SurfacePoint};
use diffsym_gmds::{GmdsParams, Surface};
use diffsym_search::coarse::CoarseParams;
use faer::Par;

/// Per mesh: d_C of the search's first, of the screen's choice and of the best candidate.
struct Chosen {
    tosca: bool,
    first: f64,
    screened: f64,
    best: f64,
}

fn main() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("no shared data: set DIFFSYM_DATA");
        std::process::exit(2);
    };
    let mut params = CoarseParams::default();
    let gmds = GmdsParams::default();
    let mut screen = 8;
    let mut meshes = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--screen" => screen = args.next().expect("a count").parse().expect("a count"),
            "--flips" => {
                params.sign_flips.kept = args.next().expect("a count").parse().expect("a count")
            }
            "--flip-eigenfunctions" => {
                params.sign_flips.eigenfunctions =
                    args.next().expect("a count").parse().expect("a count")
            }
            _ => meshes.push(a),
        }
    }
    if meshes.is_empty() {
        let tosca = [
            "cat0", "cat1", "cat2", "cat3", "centaur1", "centaur2", "david1", "david2", "horse1",
            "horse2", "michael1", "michael2",
        ];
        meshes = tosca.iter().map(|m| format!("tosca/{m}.off")).collect();
        meshes.extend((0..15).map(|i| format!("shrec16/kid{i:02}.off")));
    }
    params.search.max_symmetries = params.search.max_symmetries.max(screen + 1);
    let mut chosen = Vec::new();
    for name in &meshes {
        let support::Prepared {
            mesh,
            operators,
            basis,
            coarse,
        } = support::prepare(&data, name, &params);
        let surface = Surface::new(mesh.positions.len(), &mesh.triangles);
        let sources = &coarse.sampling.points;
        let embedding = DiffusionEmbedding::new(&basis, &params.diffusion).unwrap();
        let partner = support::truth(&data, name, &mesh);
        let vertices = support::VertexScore::new(
            mesh.positions.len(),
            &support::geodesic(&mesh, &operators),
            &partner,
        );
        println!("{name}");
        // (functional residual, d_C) per candidate, in the search's order.
        let mut candidates = Vec::new();
        for s in coarse.result.symmetries.iter().skip(1).take(screen) {
            let initial: Vec<SurfacePoint> = s
                .dense_map
                .iter()
                .map(|&q| surface.vertex_point(sources[q as usize]).unwrap())
                .collect();
            let screened = diffsym_gmds::screen(
                &embedding,
                basis.vectors.as_ref(),
                &surface,
                sources,
                &coarse.sampling.cell_area,
                &initial,
                &gmds,
                Par::Seq,
            )
            .unwrap();
            let map = diffsym_gmds::dense_map(
                &embedding,
                None,
                basis.vectors.as_ref(),
                &operators.mass,
                &mesh.positions,
                &surface,
                sources,
                &screened.images,
                &gmds,
                Par::Seq,
            )
            .unwrap();
            let (d_c, _) = vertices.score(&map.image_vertex, vertices.diameter);
            println!(
                "  #{} {:<10} search distortion {:.4}  functional residual {:.4} ({:.2} s)  d_C {:.4}",
                s.id,
                s.kind.as_str(),
                s.distortion,
                screened.functional_residual,
                screened.seconds,
                d_c
            );
            candidates.push((screened.functional_residual, d_c));
        }
        if let Some(&(_, first)) = candidates.first() {
            let screened = candidates
                .iter()
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map_or(f64::NAN, |c| c.1);
            let best = candidates.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
            chosen.push(Chosen {
                tosca: name.starts_with("tosca"),
                first,
                screened,
                best,
            });
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        match v.len() {
            0 => f64::NAN,
            n if n % 2 == 1 => v[n / 2],
            n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
        }
    };
    for (label, tosca) in [("TOSCA", true), ("kids", false)] {
        let set: Vec<&Chosen> = chosen.iter().filter(|c| c.tosca == tosca).collect();
        let column = |f: fn(&Chosen) -> f64| {
            let values: Vec<f64> = set.iter().map(|c| f(c)).collect();
            let above = values.iter().filter(|&&d| d > 0.05).count();
            format!("{:.4} ({above} above 0.05)", median(values))
        };
        println!(
            "{label} ({} meshes), median d_C: search's first {}, screened of {screen} {}, best of them {}",
            set.len(),
            column(|c| c.first),
            column(|c| c.screened),
            column(|c| c.best)
        );
    }
}
