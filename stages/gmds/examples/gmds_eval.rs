//! GMDS on shared meshes as the pipeline runs it: the best `--screen` (default 4)
//! non-identity coarse symmetries screened, the one nearest a functional isometry refined,
//! with its d_C (eq. 23, geodesic, over the dense samples) against the ground truth before
//! and after.
//!
//! `cargo run --release -p diffsym-gmds --example gmds_eval -- [--dense N]
//! [--tolerance F] [--iterations I] [--fine I] [--screen N] [MESH...]`

#[path = "../tests/support/mod.rs"]
mod support;

use diffsym_gmds::GmdsParams;
use diffsym_search::coarse::CoarseParams;

fn main() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("no shared data: set DIFFSYM_DATA");
        std::process::exit(2);
    };
    let mut params = CoarseParams::default();
    let mut gmds = GmdsParams::default();
    let mut screen = 4;
    let mut meshes = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().expect("a value after the flag");
        match a.as_str() {
            "--dense" => params.sampling.dense = value().parse().unwrap(),
            "--tolerance" => gmds.tolerance = value().parse().unwrap(),
            "--iterations" => gmds.max_iterations = value().parse().unwrap(),
            "--fine" => gmds.fine_iterations = value().parse().unwrap(),
            "--screen" => screen = value().parse().unwrap(),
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
        match support::evaluate(&data, &name, &params, &gmds, screen) {
            Some(o) => println!("{}", support::line(&o)),
            None => println!("{name}: no non-identity symmetry"),
        }
    }
}
