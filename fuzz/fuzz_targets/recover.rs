//! Feeds arbitrary bytes to `recover` (in memory, through `recover_bytes`). It must never panic,
//! and whatever it writes must be a finished, indexed recording that the reader reads without
//! damage, holding what the report counts (see `fes_fuzz::check_recover`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    fes_fuzz::check_recover(data);
});
