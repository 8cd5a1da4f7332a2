//! Load, Laplacian assembly and eigensolve on real meshes (`$DIFFSYM_DATA`).
//!
//! `cargo bench --bench eigenbasis` (filter with e.g. `-- eigensolve/david1`). Criterion reports
//! medians; the side-by-side comparison with scipy is `benches/reference/compare_eigensolvers.py`.

use std::path::PathBuf;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use diffsym_eigensolver::EigenParams;
use diffsym_loader::{load_mesh, shared_data_dir};
use faer::Par;

const MESHES: [&str; 3] = ["tosca/cat0.off", "tosca/david1.off", "classic/igea.ply"];

fn meshes() -> Vec<(String, PathBuf)> {
    let Some(data) = shared_data_dir() else {
        eprintln!("skipping: no shared data folder (set DIFFSYM_DATA)");
        return Vec::new();
    };
    MESHES
        .iter()
        .map(|m| {
            let name = PathBuf::from(m)
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            (name, data.join(m))
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let par = Par::Seq;
    for (name, path) in meshes() {
        let mesh = load_mesh(&path).expect("shared mesh loads");
        c.benchmark_group("load")
            .sample_size(10)
            .bench_function(&name, |b| b.iter(|| load_mesh(&path).unwrap()));
        c.benchmark_group("laplacian")
            .sample_size(10)
            .bench_function(&name, |b| {
                b.iter(|| diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap())
            });
        let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
        let mut group = c.benchmark_group("eigensolve");
        group
            .sample_size(10)
            .warm_up_time(Duration::from_millis(1))
            .measurement_time(Duration::from_secs(1));
        for k in [50, 100, 200] {
            let params = EigenParams {
                count: k,
                ..Default::default()
            };
            group.bench_with_input(BenchmarkId::new(&name, k), &params, |b, params| {
                b.iter(|| diffsym_eigensolver::solve(&operators, params, par).unwrap())
            });
        }
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
