//! Fuzz target: training-config parsing and validation must return `Ok` or clear errors,
//! never panic, overflow or hang, whatever the bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = rmc_fuzz::check_train_config(&rmc_fuzz::text(data));
});
