//! The coarse-symmetry figures on the shared meshes (the 12 TOSCA meshes and SHREC'16 kids
//! 00-14), held so that a regression fails CI. Skips, saying why, without `$DIFFSYM_DATA`.
//!
//! The floors are the figures last measured (README, "Coarse symmetries"), less a small
//! margin. The targets (the reflection first on every TOSCA mesh and ≥ 90 % of the kids)
//! are not reached by the search's own order, and this test says by how much; the run's
//! order after the dense maps reaches them (`tests/run.rs`,
//! `tosca_and_glued_kids_dense_maps_hold_their_measured_accuracy`).

mod support;

use diffsym_distance::MetricKind;
use diffsym_search::coarse::CoarseParams;

/// Eigenpairs per mesh: the default of the eigensolver and the cache.
const K: usize = 100;

#[test]
fn coarse_symmetries_on_tosca_and_shrec16() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("skipped: no shared data (set DIFFSYM_DATA)");
        return;
    };
    let diffusion = CoarseParams::default();
    let geodesic = CoarseParams {
        metric: MetricKind::Geodesic,
        ..CoarseParams::default()
    };
    // Geodesic sampling solves one heat problem per dense sample: a few meshes only.
    let geodesic_meshes = [
        "tosca/cat0.off",
        "shrec16/kid00.off",
        "shrec16/kid01.off",
        "shrec16/kid02.off",
    ];
    let mut outcomes = Vec::new();
    let mut geodesic_outcomes = Vec::new();
    for name in support::shared_meshes() {
        let prepared = support::prepare(&data, &name, K);
        let o = support::evaluate(&prepared, &diffusion);
        eprintln!("{}", support::line(&o));
        outcomes.push(o);
        if geodesic_meshes.contains(&name.as_str()) {
            let g = support::evaluate(&prepared, &geodesic);
            eprintln!("{}", support::line(&g));
            geodesic_outcomes.push(g);
        }
    }
    let count = |set: &[support::Outcome], prefix: &str| -> (usize, usize, usize) {
        let of: Vec<&support::Outcome> =
            set.iter().filter(|o| o.name.starts_with(prefix)).collect();
        let first = of.iter().filter(|o| o.reflection_first).count();
        let accurate = of
            .iter()
            .filter(|o| o.reflection_first && o.accuracy >= 0.9)
            .count();
        (first, accurate, of.len())
    };
    let (tosca_first, tosca_accurate, tosca) = count(&outcomes, "tosca/");
    let (kids_first, kids_accurate, kids) = count(&outcomes, "shrec16/");
    let mean_recall = outcomes.iter().map(|o| o.recall).sum::<f64>() / outcomes.len() as f64;
    let slowest = outcomes.iter().map(|o| o.seconds).fold(0.0, f64::max);
    eprintln!(
        "diffusion: reflection first on TOSCA {tosca_first}/{tosca} ({tosca_accurate} with >= 90 % of the \
         representatives within 0.05 sqrt(area)), kids {kids_first}/{kids} ({kids_accurate}); mean recall \
         {mean_recall:.2}; slowest coarse chain {slowest:.2} s"
    );
    let (geo_first, geo_accurate, geo) = count(&geodesic_outcomes, "");
    eprintln!("geodesic: reflection first on {geo_first}/{geo} ({geo_accurate} accurate)");

    // The clean null poses must stay right and accurate.
    for name in ["tosca/cat0.off", "shrec16/kid00.off"] {
        let o = outcomes.iter().find(|o| o.name == name).unwrap();
        assert!(
            o.reflection_first && o.accuracy >= 0.9,
            "{name}: {}",
            support::line(o)
        );
    }
    // Floors: measured TOSCA 12/12 (6 accurate), kids 8/15, mean recall 0.88, with the
    // dense refinement and ranking and the sign-flip seeds; less a margin of one.
    assert!(
        tosca_first >= 11,
        "TOSCA: reflection first on {tosca_first}/{tosca}"
    );
    assert!(
        tosca_accurate >= 5,
        "TOSCA: accurate reflection on {tosca_accurate}/{tosca}"
    );
    assert!(
        kids_first >= 7,
        "kids: reflection first on {kids_first}/{kids}"
    );
    assert!(mean_recall >= 0.8, "mean candidate recall {mean_recall}");
    assert!(
        geo_first >= 3,
        "geodesic: reflection first on {geo_first}/{geo}"
    );
    // Dev profile, 2 shared cores: generous against the 1 s release target.
    assert!(slowest < 5.0, "slowest coarse chain {slowest} s");
}
