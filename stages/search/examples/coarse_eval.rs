//! Prints the coarse-symmetry figures on the shared meshes (README, "Coarse symmetries"):
//! per mesh, candidate recall, whether the ground-truth reflection ranks first, the
//! representatives' accuracy and the seconds of distance + sampler + matcher + search.
//!
//! `cargo run --release -p diffsym-search --example coarse_eval -- [--metric geodesic]
//! [--t 0.002,0.02] [-k 100] [--dense 1000] [--sparse 10] [MESH...]`

#[path = "../tests/support/mod.rs"]
mod support;

use diffsym_distance::MetricKind;
use diffsym_search::coarse::CoarseParams;

fn main() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("no shared data: set DIFFSYM_DATA");
        std::process::exit(2);
    };
    let mut params = CoarseParams::default();
    let mut k = 100;
    let mut meshes = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().expect("a value after the flag");
        match a.as_str() {
            "--metric" => params.metric = value().parse().unwrap(),
            "--t" => {
                params.diffusion.times = value().split(',').map(|t| t.parse().unwrap()).collect()
            }
            "-k" => k = value().parse().unwrap(),
            "--dense" => params.sampling.dense = value().parse().unwrap(),
            "--sparse" => params.sampling.sparse = value().parse().unwrap(),
            "--radius" => params.matcher.radius = value().parse().unwrap(),
            "--delta" => params.matcher.delta_factor = value().parse().unwrap(),
            "--min-clusters" => params.matcher.min_clusters = value().parse().unwrap(),
            "--max-clusters" => params.matcher.max_clusters = value().parse().unwrap(),
            "--epsilon" => params.search.epsilon = value().parse().unwrap(),
            "--local" => params.search.local_radius = value().parse().unwrap(),
            "--ranked" => params.search.max_ranked = value().parse().unwrap(),
            "--keep" => params.search.max_symmetries = value().parse().unwrap(),
            "--free" => params.search.max_free = value().parse().unwrap(),
            "--stationary" => params.search.max_stationary = value().parse().unwrap(),
            "--fold" => params.search.dense.fold_weight = value().parse().unwrap(),
            "--anchors" => params.search.dense.anchors = value().parse().unwrap(),
            "--wide" => params.search.dense.wide = value().parse().unwrap(),
            "--wide-count" => params.search.dense.wide_count = value().parse().unwrap(),
            "--step" => params.search.dense.step = value().parse().unwrap(),
            "--rank-samples" => params.search.dense.rank_samples = value().parse().unwrap(),
            "--final-sweeps" => params.search.dense.final_sweeps = value().parse().unwrap(),
            "--sweeps" => params.search.dense.sweeps = value().parse().unwrap(),
            "--max" => params.search.distortion = diffsym_search::Distortion::Max,
            _ => meshes.push(a),
        }
    }
    if meshes.is_empty() {
        meshes = support::shared_meshes();
    }
    let (mut first, mut total, mut accurate) = (0, 0, 0);
    for name in &meshes {
        let p = support::prepare(&data, name, k);
        let o = support::evaluate(&p, &params);
        println!("{}", support::line(&o));
        total += 1;
        if o.reflection_first {
            first += 1;
            if o.accuracy >= 0.9 {
                accurate += 1;
            }
        }
    }
    let metric: MetricKind = params.metric;
    println!(
        "{metric}: reflection first on {first}/{total}, of which {accurate} with accuracy >= 0.9"
    );
}
