//! What the recording targets share: small valid recordings made in memory (the seeds the
//! structured target mutates) and the checks every input must pass.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::io::{self, Cursor, Write};
use std::path::Path;
use std::rc::Rc;

use fes_recording::reading::{ReadError, SessionLog};
use fes_recording::recording::{Durable, Recording};
use fes_recording::recover::recover_bytes;
use fes_shared::messages::{Command, Estimate, Message, Sample, Status};

/// A recording's sink in memory; clones share the bytes, so they can be read after `finish`.
#[derive(Debug, Clone, Default)]
pub struct MemSink(Rc<RefCell<Vec<u8>>>);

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

/// A small recording of ours: samples, commands, estimates and a final status over `chunks`
/// flushes (one chunk each), the config metadata and an attachment; `finished` = `finish` was
/// called (else the writer was killed after its last flush).
pub fn small_recording(compression: &str, chunks: u64, finished: bool) -> Vec<u8> {
    let sink = MemSink::default();
    let mut rec = Recording::with_sink(sink.clone(), Path::new("mem.mcap"), compression.parse().unwrap(), 0)
        .expect("an in-memory recording opens");
    let mut samples = rec.add_channel::<Sample>().unwrap();
    let mut commands = rec.add_channel::<Command>().unwrap();
    let mut estimates = rec.add_channel::<Estimate>().unwrap();
    let mut statuses = rec.add_channel::<Status>().unwrap();
    let config = fes_shared::Config::default().to_toml();
    rec.metadata("config", BTreeMap::from([("toml".into(), config)]))
        .unwrap();
    for c in 0..chunks {
        for k in c * 4..c * 4 + 4 {
            let s = Sample {
                seq: k,
                t_publish_ns: 10_000_000 * k,
                pw_us: 20.0 * k as f64,
                z_nm: 0.25 * k as f64,
                tau_fes_true_nm: if k % 3 == 0 { f64::NAN } else { 0.1 * k as f64 },
                ..Sample::default()
            };
            rec.write(&mut samples, &s).unwrap();
            let cmd = Command {
                seq: k,
                pw_us: 20.0 * k as f64,
                ..Command::default()
            };
            rec.write(&mut commands, &cmd).unwrap();
            let e = Estimate {
                seq: k,
                tau_pf_nm: -0.5 * k as f64,
                ..Estimate::default()
            };
            rec.write(&mut estimates, &e).unwrap();
        }
        rec.flush().unwrap();
    }
    rec.write(&mut statuses, &Status::default()).unwrap();
    rec.attach("calibration.json", "application/json", b"{\"a\":1}", 7)
        .unwrap();
    rec.flush().unwrap();
    // Killed after that flush: what the sink holds now, without the summary finish writes.
    let killed = sink.0.borrow().clone();
    rec.finish().unwrap();
    if finished { sink.0.take() } else { killed }
}

/// Every payload of a log as bytes, topic by topic: a comparison that NaNs cannot fool.
pub fn payload_bytes(log: &SessionLog) -> Vec<Vec<u8>> {
    fn all<M: Message>(ms: &[M]) -> Vec<u8> {
        ms.iter().flat_map(|m| m.as_bytes().to_vec()).collect()
    }
    vec![
        all(&log.samples),
        all(&log.estimates),
        all(&log.commands),
        all(&log.calibrations),
        all(&log.statuses),
    ]
}

/// Errors that say the file is not sound MCAP (as opposed to sound MCAP that is not ours).
pub fn is_damage(e: &ReadError) -> bool {
    matches!(
        e,
        ReadError::NotMcap { .. } | ReadError::Damaged { .. } | ReadError::BadChunk { .. }
    )
}

/// Reads `bytes` (must not panic); Ok is returned as is.
pub fn read(bytes: &[u8]) -> Result<SessionLog, ReadError> {
    SessionLog::from_bytes(Path::new("fuzz.mcap"), bytes)
}

/// Reads `bytes`, recovers them in memory and checks what comes out: a finished, indexed MCAP file holding
/// exactly the messages the report counts, that the reader reads without damage; and when the
/// input itself read cleanly and recovery met no damage, the same log.
pub fn check_recover(bytes: &[u8]) {
    let original = read(bytes);
    let Ok((report, out)) = recover_bytes(Path::new("fuzz.mcap"), bytes, Cursor::new(Vec::new()))
    else {
        // The only refusal of an in-memory recovery is an input without the magic.
        assert!(
            !bytes.starts_with(mcap::MAGIC),
            "recover refused an MCAP input"
        );
        return;
    };
    let out = out.into_inner();
    assert!(
        matches!(mcap::Summary::read(&out), Ok(Some(_))),
        "the recovered file is not indexed"
    );
    let messages = mcap::MessageStream::new(&out)
        .expect("the recovered file streams")
        .map(|m| m.expect("every recovered message reads"))
        .count() as u64;
    assert_eq!(messages, report.messages, "the report miscounts: {report}");
    let recovered = match read(&out) {
        Ok(log) => log,
        Err(e) => {
            assert!(!is_damage(&e), "the recovered file is damaged: {e}");
            return;
        }
    };
    assert!(recovered.finished, "the recovered file is not finished");
    if report.damage.is_none()
        && let Ok(original) = original
    {
        assert_eq!(payload_bytes(&recovered), payload_bytes(&original));
        assert_eq!(recovered.metadata, original.metadata);
        assert_eq!(recovered.attachments, original.attachments);
    }
}
