//! Text as a vehicle and as a sand parameter file; what parses must also linearize or fail
//! with an error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sandvib_model::{Gp, Params, Region, Sand, Vehicle};

static EV: &str = include_str!("../../data-samples/vehicles/ev-csuv.toml");
static SAND: &str = include_str!("../../data-samples/sand/dry-sand.toml");

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let v = Vehicle::from_toml(text, "fuzz.toml");
    let s = Sand::from_toml(text, "fuzz.toml");
    let (Ok((v, _)), Ok((s, _))) = (
        v.or_else(|_| Vehicle::from_toml(EV, "ev")),
        s.or_else(|_| Sand::from_toml(SAND, "sand")),
    ) else {
        return;
    };
    let p = Params::new(v, s);
    for region in [Region::Linear, Region::NonLinear] {
        if let Ok(gp) = Gp::new(&p, region) {
            let _ = gp.factor();
        }
    }
});
