//! Feeds arbitrary bytes to the recording reader (`SessionLog::from_bytes`) and to the offline
//! trial loader built on it (`Trial::from_mcap`). Neither may panic, and they must agree: a file
//! the reader reads with samples is a trial of exactly those samples.
#![no_main]

use std::path::Path;

use fes_offline::trial::Trial;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let log = fes_fuzz::read(data);
    let trial = Trial::from_mcap(Path::new("fuzz.mcap"), data);
    match (&log, &trial) {
        (Ok(log), Ok(trial)) => {
            assert_eq!(trial.rows.len(), log.samples.len());
            for (row, s) in trial.rows.iter().zip(&log.samples) {
                assert_eq!(row.pw_us.to_bits(), s.pw_us.to_bits());
                assert_eq!(row.z_nm.to_bits(), s.z_nm.to_bits());
            }
        }
        (Ok(log), Err(_)) => assert!(
            log.samples.is_empty(),
            "the reader read samples the trial refused"
        ),
        (Err(_), Ok(_)) => panic!("the trial read a file the reader refused"),
        (Err(e), Err(_)) => assert!(!e.to_string().is_empty()),
    }
});
