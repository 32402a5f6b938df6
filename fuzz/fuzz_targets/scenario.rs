//! Fuzz target: scenario parsing and validation must return `Ok` or positioned errors, never
//! panic, overflow or hang, whatever the bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = rmc_fuzz::check_scenario(&rmc_fuzz::text(data));
});
