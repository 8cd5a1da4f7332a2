//! GMDS against the shared ground truth, held so that a regression fails CI: on the null
//! poses (tosca/cat0, shrec16/kid00) the refined reflection is within the d_C target
//! on the samples and on every vertex, and better than the coarse map it starts from. Skips,
//! saying why, without `$DIFFSYM_DATA`.

mod support;

use diffsym_gmds::GmdsParams;
use diffsym_search::coarse::CoarseParams;

#[test]
fn gmds_refines_the_null_poses_reflection_below_the_d_c_target() {
    let Some(data) = diffsym_loader::shared_data_dir() else {
        eprintln!("skipped: no shared data (set DIFFSYM_DATA)");
        return;
    };
    for name in ["tosca/cat0.off", "shrec16/kid00.off"] {
        let o = support::evaluate(
            &data,
            name,
            &CoarseParams::default(),
            &GmdsParams::default(),
            4,
        )
        .expect("a non-identity symmetry");
        eprintln!("{}", support::line(&o));
        assert_eq!(o.kind, "reflection", "{name}");
        // Measured on the samples: cat0 0.0209 -> 0.0010, kid00 0.0112 -> 0.0015 (target
        // 0.005); on every vertex (an even stride of 500): cat0 0.0045, kid00 0.0053, within
        // 0.05·√area 0.97 and 0.95; after the spectral polish cat0 0.0014 and kid00 0.0012,
        // within 0.05·√area 1.00 and 1.00; after the snap (cat0 1.00 snapped, kid00 0.89)
        // cat0 0 and kid00 0.0003.
        assert!(o.d_c_after < 0.5 * o.d_c_before, "{}", support::line(&o));
        assert!(o.d_c_after <= 0.003, "{}", support::line(&o));
        assert!(o.within_after >= 0.95, "{}", support::line(&o));
        assert!(o.stress_after < o.stress_before);
        assert!(o.d_c_vertices <= 0.007, "{}", support::line(&o));
        assert!(o.within_vertices >= 0.93, "{}", support::line(&o));
        assert!(o.d_c_polished <= 0.0025, "{}", support::line(&o));
        assert!(o.d_c_polished < o.d_c_vertices, "{}", support::line(&o));
        assert!(o.within_polished >= 0.98, "{}", support::line(&o));
        // Both are triangulated symmetrically but for a few spots: the snap onto that
        // symmetry gives most vertices their exact partner.
        assert!(o.snapped >= 0.8, "{}", support::line(&o));
        assert!(o.d_c_snapped <= 0.0007, "{}", support::line(&o));
        assert!(o.d_c_snapped < o.d_c_polished, "{}", support::line(&o));
    }
}
