//! Fuzz target: every scenario that validates also simulates, for a bounded number of
//! decisions under each baseline, without a panic or a broken invariant.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rmc_engine::policy::Baseline;

fuzz_target!(|data: &[u8]| {
    if let Some(sc) = rmc_fuzz::check_scenario(&rmc_fuzz::text(data)) {
        for policy in Baseline::ALL {
            rmc_fuzz::simulate_capped(&sc, policy, 1, 200, 3600);
        }
    }
});
