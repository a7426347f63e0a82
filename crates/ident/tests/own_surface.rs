//! A generated test day on courses drawn from the filter's own surface model
//! ([`common::model_surface`]: the model is exactly right there), fitted as `sandvib fit`
//! fits, with the steeper part on.
//!
//! Why this day: `examples/coverage` day 6 with `COVERAGE_SURFACE_MODEL=1 COVERAGE_STEEP=1`
//! failed ("the filter's state is not finite at t = 0.004 s") in the knee check after the
//! estimate: that check's line search asked for the steeper part's corner at 44 nm. The fit
//! must end with its estimate, the check bounded to where the filter is defined.
//!
//! Since the surface block is discretized exactly in the covariance step (2026-12-24) the
//! steeper part ends at its lower bound on this day, as it should on a course that has none
//! (the step's error, which grew with the speed, had read as a steeper slope), so the knee
//! check no longer runs here; its bound is held by `mismatch`'s unit test
//! `an_alternative_ends_at_its_bound`, and this test holds the estimates and that the
//! steeper part is not found where there is none.

mod common;

use sandvib_ident::pem::fit;
use sandvib_model::ParamId;

const FACTORS: [f64; 7] = [0.5, 1.6, 0.7, 1.4, 0.6, 1.8, 0.75];

#[test]
fn a_check_that_goes_too_far_does_not_fail_the_fit() {
    let map = common::sample_map();
    let ev = common::params("vehicles/ev-csuv.toml");
    let loaded = common::params("vehicles/ev-csuv-loaded.toml");
    let tmp = std::env::temp_dir().join(format!("sandvib-own-surface-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let runs = common::generated_day((&ev, &loaded), 6, &|d| {
        common::generated_run(&tmp, &map, d, &common::model_surface(d.seed))
    });
    let mut fs = common::settings_from(&ev, &FACTORS, 60);
    fs.channels.retain(|(c, _)| c != "accel_body");
    let mut pem = common::pem_defaults();
    pem.surface.steep_rms = 0.002;
    pem.surface.steep_rms_free = true;
    let res = fit(&runs, &fs, &pem, None).unwrap();
    // Measured before the exact block: f0 +0.1, c0 +0.0, a0 +0.6, a1 −1.7, e0 +0.4, k_slip
    // −0.0, tau_kt +0.1 %.
    for (i, id) in fs.free.iter().enumerate() {
        let (truth, est, (lo, hi)) = (ev.get(*id), res.estimate[i], res.ci95[i]);
        let limit = if *id == ParamId::A1 { 5.0 } else { 2.0 };
        let err = 100.0 * (est / truth - 1.0);
        assert!(err.abs() < limit, "{} {err:+.2} %", id.info().name);
        assert!(
            lo <= truth && truth <= hi,
            "{} = {truth:e} outside [{lo:e}, {hi:e}]",
            id.info().name
        );
    }
    // The steeper part at its lower bound (1e-5 m), so the knee check does not apply.
    let pem_res = res.pem.as_ref().unwrap();
    assert!(
        pem_res.model.steep_rms < 1.001e-5,
        "the steeper part found at {} m on a course without one",
        pem_res.model.steep_rms
    );
    assert!(
        pem_res
            .mismatch
            .iter()
            .all(|c| c.alternative != "shorter_steep_corner"),
        "the knee check ran: {:?}",
        pem_res.mismatch
    );
}
