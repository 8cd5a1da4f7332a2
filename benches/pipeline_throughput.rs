//! Pipeline throughput: the ten camel poses and the fifteen SHREC'16 kids through
//! load → laplacian → eigen (k = 100, no cache) → distance → sampler → matcher → search →
//! reporter, with 1 and with 2 eigensolver
//! workers. Prints, per configuration, the median over `REPEATS` runs of meshes/s and the
//! per-stage table of the median run, plus the eigensolver's aggregate core use.
//!
//! `cargo bench --bench pipeline_throughput` (needs `$DIFFSYM_DATA`).

use diffsym::pipeline::{RunOptions, StageWorkers, run};
use diffsym::runtime::RunReport;
use diffsym_eigensolver::EigenParams;
use diffsym_loader::shared_data_dir;

const REPEATS: usize = 3;

fn main() {
    let Some(data) = shared_data_dir() else {
        eprintln!("skipping: no shared data folder (set DIFFSYM_DATA)");
        return;
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    for eigen_workers in [1, 2] {
        let mut reports: Vec<RunReport> = (0..REPEATS)
            .map(|_| {
                let out = tempfile::tempdir().expect("temporary folder");
                let options = RunOptions {
                    inputs: vec![data.join("camel"), data.join("shrec16")],
                    out: out.path().to_owned(),
                    eigen: EigenParams {
                        count: 100,
                        ..Default::default()
                    },
                    coarse: Default::default(),
                    gmds: Default::default(),
                    report: Default::default(),
                    refine: diffsym::pipeline::DEFAULT_REFINE,
                    screen: diffsym::pipeline::DEFAULT_SCREEN,
                    cache: None,
                    force: true,
                    workers: StageWorkers {
                        load: 1,
                        laplacian: 1,
                        eigen: eigen_workers,
                    },
                    queue: 2,
                    jobs: None,
                    cancel: None,
                };
                run(&options, |_| {}, |_| {}).expect("run completes").report
            })
            .collect();
        reports.sort_by(|a, b| a.items_per_s.total_cmp(&b.items_per_s));
        let median = &reports[REPEATS / 2];
        let eigen = median.stage("eigen").expect("eigen stage");
        println!(
            "eigen workers {eigen_workers}: {} meshes, median {:.2} meshes/s (runs: {}), wall {:.1} s, \
             eigensolver busy {:.0} % of {cores} cores",
            median.done,
            median.items_per_s,
            reports
                .iter()
                .map(|r| format!("{:.2}", r.items_per_s))
                .collect::<Vec<_>>()
                .join(", "),
            median.wall_s,
            100.0 * eigen.busy_s / (median.wall_s * cores as f64),
        );
        println!("{}", median.table());
    }
    println!("peak resident memory of the whole bench: {}", peak_rss());
}

/// `VmHWM` from /proc (Linux), the process's peak resident set size.
fn peak_rss() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .map(|l| l["VmHWM:".len()..].trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}
