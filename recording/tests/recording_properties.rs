//! Property tests of the recording reader and `recover`: a recording cut anywhere reads without a
//! panic, and recovery brings back every chunk completed before the cut, bit for bit; flipped or
//! inserted bytes never panic either, and whatever recovery writes reads back without damage.
//!
//! proptest draws from its own generator, seeded here with a fixed value (no failure files
//! written): every run checks the same cases.

use std::cell::RefCell;
use std::io::{self, Cursor, Write};
use std::path::Path;
use std::rc::Rc;

use fes_recording::reading::{ReadError, SessionLog};
use fes_recording::recording::{Durable, Recording};
use fes_recording::recover::recover_bytes;
use fes_shared::messages::{Message, Sample};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: RngSeed::Fixed(0x0FE5_4EC0),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// A sink in memory whose clones share the bytes.
#[derive(Debug, Clone, Default)]
struct MemSink(Rc<RefCell<Vec<u8>>>);

impl Write for MemSink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.borrow_mut().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Durable for MemSink {
    fn sync_data(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// A recording of `per_chunk[i]` samples in chunk i (one flush each), killed after the last
/// flush (`finished` false) or finished; with the file length at the end of every chunk and the
/// samples written by then.
struct Written {
    bytes: Vec<u8>,
    /// (length of the file after flush i, samples in chunks 0..=i)
    flushes: Vec<(usize, usize)>,
    samples: Vec<Sample>,
}

/// Sizes only: a failing case prints the file's shape, not its bytes.
impl std::fmt::Debug for Written {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Written")
            .field("len", &self.bytes.len())
            .field("flushes", &self.flushes)
            .finish_non_exhaustive()
    }
}

fn write(compression: &str, per_chunk: &[usize], finished: bool) -> Written {
    let sink = MemSink::default();
    let mut rec = Recording::with_sink(
        sink.clone(),
        Path::new("mem"),
        compression.parse().unwrap(),
        0,
    )
    .unwrap();
    let mut ch = rec.add_channel::<Sample>().unwrap();
    let (mut samples, mut flushes) = (Vec::new(), Vec::new());
    for &n in per_chunk {
        for _ in 0..n {
            let k = samples.len() as u64;
            let s = Sample {
                seq: k,
                t_publish_ns: 10_000_000 * k,
                pw_us: (k % 50) as f64 * 7.0,
                z_nm: -0.125 * k as f64,
                tau_fes_true_nm: if k % 5 == 0 { f64::NAN } else { 0.3 * k as f64 },
                ..Sample::default()
            };
            rec.write(&mut ch, &s).unwrap();
            samples.push(s);
        }
        rec.flush().unwrap();
        flushes.push((sink.0.borrow().len(), samples.len()));
    }
    // Killed after its last flush: what the sink holds now, without the summary finish writes.
    let killed = sink.0.borrow().clone();
    rec.finish().unwrap();
    let bytes = if finished { sink.0.take() } else { killed };
    Written {
        bytes,
        flushes,
        samples,
    }
}

fn read(bytes: &[u8]) -> Result<SessionLog, ReadError> {
    SessionLog::from_bytes(Path::new("prop.mcap"), bytes)
}

fn bytes_of(samples: &[Sample]) -> Vec<u8> {
    samples.iter().flat_map(|s| s.as_bytes().to_vec()).collect()
}

/// Recovers `bytes` in memory; the output must be sound MCAP that the reader reads without
/// damage. Returns its samples (None: the input was not MCAP).
fn recover_and_read(bytes: &[u8]) -> Result<Option<Vec<Sample>>, TestCaseError> {
    let Ok((report, out)) = recover_bytes(Path::new("prop.mcap"), bytes, Cursor::new(Vec::new()))
    else {
        prop_assert!(!bytes.starts_with(mcap::MAGIC), "an MCAP input was refused");
        return Ok(None);
    };
    let out = out.into_inner();
    match read(&out) {
        Ok(log) => {
            prop_assert!(log.finished);
            prop_assert_eq!(log.samples.len() as u64, report.messages, "{}", report);
            Ok(Some(log.samples))
        }
        Err(ReadError::Foreign { .. }) => {
            prop_assert_eq!(report.messages, 0);
            Ok(Some(Vec::new()))
        }
        Err(e) => Err(TestCaseError::fail(format!(
            "recovered file unreadable: {e}"
        ))),
    }
}

fn recording() -> impl Strategy<Value = Written> {
    (
        prop::sample::select(vec!["zstd", "lz4", "none"]),
        proptest::collection::vec(1usize..40, 1..5),
        any::<bool>(),
    )
        .prop_map(|(compression, per_chunk, finished)| write(compression, &per_chunk, finished))
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn a_cut_recording_recovers_every_chunk_completed_before_the_cut(
        w in recording(),
        at in 0.0f64..=1.0,
    ) {
        let cut = (at * w.bytes.len() as f64) as usize;
        let cut_bytes = &w.bytes[..cut];
        // The reader: no panic; whatever it returns is a prefix of what was written.
        if let Ok(log) = read(cut_bytes) {
            let n = log.samples.len();
            prop_assert!(n <= w.samples.len());
            prop_assert_eq!(bytes_of(&log.samples), bytes_of(&w.samples[..n]));
        }
        let Some(recovered) = recover_and_read(cut_bytes)? else {
            prop_assert!(cut < mcap::MAGIC.len());
            return Ok(());
        };
        let complete = w
            .flushes
            .iter()
            .take_while(|(len, _)| *len <= cut)
            .last()
            .map_or(0, |(_, n)| *n);
        prop_assert!(
            recovered.len() >= complete,
            "cut at {} of {}: {} samples back, {} were in complete chunks",
            cut, w.bytes.len(), recovered.len(), complete
        );
        prop_assert_eq!(bytes_of(&recovered), bytes_of(&w.samples[..recovered.len()]));
    }

    #[test]
    fn damaged_recordings_never_panic_and_recover_to_sound_files(
        w in recording(),
        edits in proptest::collection::vec((0.0f64..1.0, any::<u8>(), 0u8..3), 1..6),
    ) {
        let mut bytes = w.bytes.clone();
        for (at, value, kind) in edits {
            let i = ((at * bytes.len() as f64) as usize).min(bytes.len().saturating_sub(1));
            match kind {
                0 if !bytes.is_empty() => bytes[i] ^= value | 1,
                1 => bytes.insert(i, value),
                _ if !bytes.is_empty() => {
                    bytes.remove(i);
                }
                _ => {}
            }
        }
        // Every chunk is CRC-checked before its records are used: damage is an error or changes
        // nothing read, never a wrong value.
        if let Ok(log) = read(&bytes) {
            let n = log.samples.len();
            prop_assert!(n <= w.samples.len());
            prop_assert_eq!(bytes_of(&log.samples), bytes_of(&w.samples[..n]));
        }
        if let Some(recovered) = recover_and_read(&bytes)? {
            let n = recovered.len();
            prop_assert!(n <= w.samples.len());
            prop_assert_eq!(bytes_of(&recovered), bytes_of(&w.samples[..n]));
        }
    }
}
