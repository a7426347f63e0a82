//! Generated test days whose runs differ little in static load: every case in
//! `tests/load-cases/` is a day of `examples/coverage` (two EV runs, one run of the EV with
//! more sprung mass), fitted from the recovery start with `sandvib fit`'s defaults. The
//! truth must be inside every 95 % interval, a0's and a1's held by the line through the
//! loads' static sinkages ([`sandvib_ident::pem::fit`]).

mod common;

use sandvib_ident::pem::fit;
use sandvib_model::ParamId;

const FACTORS: [f64; 7] = [0.5, 1.6, 0.7, 1.4, 0.6, 1.8, 0.75];

#[derive(serde::Deserialize)]
struct Case {
    sprung_mass_added: f64,
    day: u64,
}

#[test]
fn close_loads_give_intervals_that_hold() {
    let map = common::sample_map();
    let ev = common::params("vehicles/ev-csuv.toml");
    let tmp = std::env::temp_dir().join(format!("sandvib-close-loads-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    for (path, case) in common::cases::<Case>("load-cases") {
        let other = common::with_added_sprung_mass(&ev, case.sprung_mass_added);
        let runs = common::generated_day((&ev, &other), case.day, &|d| {
            common::generated_run(&tmp, &map, d, &common::course_surface(d.seed))
        });
        let fs = common::settings_from(&ev, &FACTORS, 80);
        let res = fit(&runs, &fs, &common::pem_defaults(), None)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let lines = res.pem.as_ref().unwrap().load_sinkages.as_ref();
        let lines = lines.unwrap_or_else(|| panic!("{}: no load line", path.display()));
        assert_eq!(lines.loads.len(), 2, "{}", path.display());
        for (i, id) in fs.free.iter().enumerate() {
            let (truth, (lo, hi)) = (ev.get(*id), res.ci95[i]);
            assert!(
                lo <= truth && truth <= hi,
                "{}: {} = {truth:e} outside [{lo:e}, {hi:e}] (estimate {:e})",
                path.display(),
                id.info().name,
                res.estimate[i]
            );
        }
        // The line, not the likelihood, holds a0 here: its interval is the wider.
        let ia0 = fs.free.iter().position(|p| *p == ParamId::A0).unwrap();
        assert_eq!(res.ci95[ia0].0, lines.a0_ci95.0, "{}", path.display());
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
