//! Each fit run's own static level, and the loads' line widened where the levels scatter
//! beyond their errors (`sandvib_ident::pem::split::run_levels`): every case in
//! `tests/level-cases/` is a generated day of two EV runs and one with more sprung mass,
//! the second EV run's level raised by a constant height under it (what a wave longer than
//! the runs gives), fitted from the recovery start with `sandvib fit`'s defaults.

mod common;

use sandvib_ident::pem::fit;
use sandvib_model::ParamId;

const FACTORS: [f64; 7] = [0.5, 1.6, 0.7, 1.4, 0.6, 1.8, 0.75];

#[derive(serde::Deserialize)]
struct Case {
    day: u64,
    sprung_mass_added: f64,
    offset_mm: f64,
    widened: bool,
}

#[test]
fn the_runs_levels_show_an_offset_and_widen_the_loads_line_by_it() {
    let map = common::sample_map();
    let ev = common::params("vehicles/ev-csuv.toml");
    let tmp = std::env::temp_dir().join(format!("sandvib-run-levels-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    for (path, case) in common::cases::<Case>("level-cases") {
        let name = path.display();
        let heavy = common::with_added_sprung_mass(&ev, case.sprung_mass_added);
        // The truth of the second run: its static level raised by the offset (a constant
        // height under the tyre adds to a1 in z_0 = a0 F_z + a1 + h), logged as the EV.
        let mut raised = ev;
        raised.set(ParamId::A1, ev.get(ParamId::A1) + 1e-3 * case.offset_mm);
        let s = 1000 * case.day;
        let run = |name, params, torque_high, seed| common::DayRun {
            name,
            params,
            torque_high,
            seed,
        };
        let runs = vec![
            common::generated_run(
                &tmp,
                &map,
                &run("ev-190", &ev, 190.0, s + 1),
                &common::course_surface(s + 1),
            ),
            common::logged_run(
                &tmp,
                &map,
                &run("ev-225", &ev, 225.0, s + 2),
                &common::generated_truth(
                    &run("ev-225", &raised, 225.0, s + 2),
                    &common::course_surface(s + 2),
                ),
            ),
            common::generated_run(
                &tmp,
                &map,
                &run("heavy-210", &heavy, 210.0, s + 3),
                &common::course_surface(s + 3),
            ),
        ];
        let fs = common::settings_from(&ev, &FACTORS, 80);
        let res = fit(&runs, &fs, &common::pem_defaults(), None)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let line = res.pem.as_ref().unwrap().load_sinkages.as_ref();
        let line = line.unwrap_or_else(|| panic!("{name}: no loads' line"));
        let levels = &line.run_levels;
        assert_eq!(levels.len(), 3, "{name}: {levels:?}");
        // The second run reads a level above the first (they share the load), beyond three
        // standard errors of the difference where the offset is there, within them where
        // not. Only a part of it (1.2 of 6.4 mm on `apart`, as on mix day 17: the filter
        // takes the rest as surface height under the run), but far beyond its errors.
        let seen = levels[1].level - levels[0].level;
        let sd = levels[0].level_std.hypot(levels[1].level_std);
        println!(
            "{name}: levels {:?} mm, the second above the first by {:.2} ± {:.2} mm",
            levels.iter().map(|l| 1e3 * l.level).collect::<Vec<_>>(),
            1e3 * seen,
            1e3 * sd
        );
        let shows = seen / sd > 3.0;
        assert_eq!(
            shows,
            case.offset_mm > 0.0,
            "{name}: the levels differ by {:.2} ± {:.2} mm, the offset is {} mm",
            1e3 * seen,
            1e3 * sd,
            case.offset_mm
        );
        let (chi2, dof) = line.level_scatter.unwrap();
        assert_eq!(
            line.scale > 1.0,
            case.widened,
            "{name}: χ² {chi2:.2} on {dof}, scale {}",
            line.scale
        );
        // a0 and a1 hold the truth: the offset's run is a load's own level the line's
        // errors take in.
        for id in [ParamId::A0, ParamId::A1] {
            let i = fs.free.iter().position(|p| *p == id).unwrap();
            let (truth, (lo, hi)) = (ev.get(id), res.ci95[i]);
            assert!(
                lo <= truth && truth <= hi,
                "{name}: {} = {truth:e} outside [{lo:e}, {hi:e}] (estimate {:e}, scale {})",
                id.info().name,
                res.estimate[i],
                line.scale
            );
        }
    }
}
