//! The triangulation's own reflection, found without a metric map
//! ([`diffsym_gmds::triangulation_reflection`]), against the ground truth of shared meshes:
//! the fraction of the vertices it reaches, how many of those (with a true partner) it sends
//! exactly to their partner or to a neighbour of it, and the time.
//!
//! `cargo run --release -p diffsym-gmds --example triangulation_eval -- shrec16/kid12.off tosca/david1.off`
//! (meshes relative to the shared data, their ground truth found by name; `MESH=TRUTH` names
//! the ground-truth file, e.g. for a copy written by `diffsym perturb`).

use diffsym_gmds::{Surface, triangulation_reflection};
use diffsym_loader::ground_truth::SymmetryGroundTruth;
use std::time::Instant;

fn main() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("no shared data (set DIFFSYM_DATA)");
        std::process::exit(2);
    };
    for arg in std::env::args().skip(1) {
        let (name, truth_path) = match arg.split_once('=') {
            Some((name, truth)) => (name.to_string(), std::path::PathBuf::from(truth)),
            None => (arg.clone(), SymmetryGroundTruth::path_for(&data, &arg)),
        };
        let mesh = match diffsym_loader::load_mesh(&data.join(&name)) {
            Ok(mesh) => mesh,
            Err(e) => {
                eprintln!("{name}: {e}");
                continue;
            }
        };
        let truth = match SymmetryGroundTruth::read(&truth_path) {
            Ok(truth) => truth.on_cleaned(&mesh),
            Err(e) => {
                eprintln!("{name}: {e}");
                continue;
            }
        };
        let surface = Surface::new(mesh.positions.len(), &mesh.triangles);
        let clock = Instant::now();
        let found = triangulation_reflection(&surface);
        let seconds = clock.elapsed().as_secs_f64();
        let Some(found) = found else {
            println!("{name:<20} none ({seconds:.3} s)");
            continue;
        };
        let (mut scored, mut exact, mut near) = (0usize, 0usize, 0usize);
        for (v, partner) in truth.iter().enumerate() {
            let (Some(partner), true) = (partner, found.snapped[v]) else {
                continue;
            };
            let image = found.image_vertex[v];
            scored += 1;
            exact += usize::from(image == *partner);
            near +=
                usize::from(image == *partner || surface.neighbours(*partner).any(|u| u == image));
        }
        let of = |count: usize| count as f64 / scored.max(1) as f64;
        println!(
            "{name:<20} reached {:.3} of the vertices; of its {scored} with a partner: exact {:.3}, within a ring {:.3} ({seconds:.3} s)",
            found.fraction(),
            of(exact),
            of(near)
        );
    }
}
