//! Distance cache + sampler + matcher + search on `tosca/cat0.off` and `tosca/david1.off`
//! with the eigenbasis computed beforehand (as the cache serves it): the target is
//! ≤ 1 s per mesh. `cargo bench -p diffsym-search --bench coarse`.

use criterion::{Criterion, criterion_group, criterion_main};
use diffsym_search::coarse::{CoarseParams, coarse_symmetries};
use faer::Par;

fn coarse(c: &mut Criterion) {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("skipped: no shared data (set DIFFSYM_DATA)");
        return;
    };
    let mut group = c.benchmark_group("coarse");
    group.sample_size(10);
    for name in ["cat0", "david1"] {
        let mesh =
            diffsym_loader::load_mesh(&data.join("tosca").join(format!("{name}.off"))).unwrap();
        let operators = diffsym_laplacian::assemble(&mesh.positions, &mesh.triangles).unwrap();
        let basis = diffsym_eigensolver::solve(&operators, &Default::default(), Par::Seq).unwrap();
        let params = CoarseParams::default();
        group.bench_function(name, |b| {
            b.iter(|| {
                coarse_symmetries(
                    &mesh.positions,
                    &mesh.triangles,
                    &operators,
                    &basis,
                    &params,
                    Par::Seq,
                )
                .unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, coarse);
criterion_main!(benches);
