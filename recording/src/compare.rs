//! Compares two recordings message by message: is a replay the recorded session, bit for bit?
//!
//! Messages are paired by `seq`. Stamps (`t_sample_ns`, `t_publish_ns`, a sample's
//! `command_latency_ns`) are this run's clock, not results, and are left out, as is the
//! `REPLAYED` flag a replay adds to its samples. Everything else must be identical in its bits.

use std::collections::BTreeMap;

use fes_shared::messages::{Calibration, Command, Message, sample_flags};

use crate::fields::{Value, fields, first_difference};
use crate::reading::SessionLog;

/// Fields that are clock readings of the run, not what it computed.
const STAMPS: [&str; 3] = ["t_sample_ns", "t_publish_ns", "command_latency_ns"];

/// The topics `compare` can check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Topic {
    Sample,
    Estimate,
    Calibration,
    Command,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub seq: u64,
    pub field: String,
    pub a: Value,
    pub b: Value,
}

/// The outcome for one topic.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TopicReport {
    pub topic: String,
    /// Messages present in both, compared.
    pub compared: u64,
    pub identical: u64,
    pub first_difference: Option<Difference>,
    /// Sequence numbers present in only one file, inside the range both cover.
    pub only_in_a: Vec<u64>,
    pub only_in_b: Vec<u64>,
    /// Messages outside the range both cover (a session stopped earlier, say).
    pub outside_overlap: u64,
}

impl TopicReport {
    pub fn same(&self) -> bool {
        self.compared > 0
            && self.first_difference.is_none()
            && self.only_in_a.is_empty()
            && self.only_in_b.is_empty()
    }
}

impl std::fmt::Display for TopicReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} compared, {} identical",
            self.topic, self.compared, self.identical
        )?;
        if self.outside_overlap > 0 {
            write!(f, ", {} outside the common range", self.outside_overlap)?;
        }
        if let Some(d) = &self.first_difference {
            write!(
                f,
                "; first difference at seq {}: {} = {} vs {}",
                d.seq, d.field, d.a, d.b
            )?;
        }
        for (which, seqs) in [("first", &self.only_in_a), ("second", &self.only_in_b)] {
            if let Some(s) = seqs.first() {
                write!(
                    f,
                    "; {} only in the {which} file (first seq {s})",
                    seqs.len()
                )?;
            }
        }
        if self.compared == 0 {
            write!(f, "; nothing to compare")?;
        }
        Ok(())
    }
}

fn compare_messages<M: Message>(topic: &str, a: &[M], b: &[M], clear_flags: u32) -> TopicReport {
    let fields = fields::<M>();
    let mut report = TopicReport {
        topic: topic.into(),
        ..TopicReport::default()
    };
    let index = |ms: &[M]| -> BTreeMap<u64, M> { ms.iter().map(|m| (m.seq(), *m)).collect() };
    let (ia, ib) = (index(a), index(b));
    let range = |i: &BTreeMap<u64, M>| Some((*i.keys().next()?, *i.keys().next_back()?));
    let (Some((a0, a1)), Some((b0, b1))) = (range(&ia), range(&ib)) else {
        return report;
    };
    let (lo, hi) = (a0.max(b0), a1.min(b1));
    let clear = |mut m: M| {
        if clear_flags != 0
            && let Some(flags) = fields.iter().find(|f| f.name == "flags")
        {
            let bytes = bytemuck::bytes_of_mut(&mut m);
            let at = flags.offset;
            let v = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) & !clear_flags;
            bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
        }
        m
    };
    for (seq, ma) in &ia {
        if !(lo..=hi).contains(seq) {
            report.outside_overlap += 1;
            continue;
        }
        let Some(mb) = ib.get(seq) else {
            report.only_in_a.push(*seq);
            continue;
        };
        report.compared += 1;
        match first_difference(&fields, &clear(*ma), &clear(*mb), &STAMPS) {
            None => report.identical += 1,
            Some((field, va, vb)) => {
                if report.first_difference.is_none() {
                    report.first_difference = Some(Difference {
                        seq: *seq,
                        field,
                        a: va,
                        b: vb,
                    });
                }
            }
        }
    }
    for seq in ib.keys() {
        if !(lo..=hi).contains(seq) {
            report.outside_overlap += 1;
        } else if !ia.contains_key(seq) {
            report.only_in_b.push(*seq);
        }
    }
    report
}

/// Compares `topics` of two recordings.
pub fn compare(a: &SessionLog, b: &SessionLog, topics: &[Topic]) -> Vec<TopicReport> {
    topics
        .iter()
        .map(|t| match t {
            Topic::Sample => {
                compare_messages("sample", &a.samples, &b.samples, sample_flags::REPLAYED)
            }
            Topic::Estimate => compare_messages("estimate", &a.estimates, &b.estimates, 0),
            Topic::Calibration => {
                compare_messages::<Calibration>("calibration", &a.calibrations, &b.calibrations, 0)
            }
            Topic::Command => compare_messages::<Command>("command", &a.commands, &b.commands, 0),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use fes_shared::messages::{Estimate, Sample};

    fn log(estimates: Vec<Estimate>) -> SessionLog {
        SessionLog {
            estimates,
            ..SessionLog::default()
        }
    }

    fn est(seq: u64, tau: f64, t_pub: u64) -> Estimate {
        Estimate {
            seq,
            tau_pf_nm: tau,
            t_publish_ns: t_pub,
            ..Estimate::default()
        }
    }

    #[test]
    fn stamps_do_not_count_and_values_do() {
        let a = log((0..10).map(|k| est(k, k as f64, k)).collect());
        let b = log((0..10).map(|k| est(k, k as f64, 1000 + k)).collect());
        let r = &compare(&a, &b, &[Topic::Estimate])[0];
        assert!(r.same(), "{r}");
        assert_eq!(r.identical, 10);

        let mut changed: Vec<Estimate> = (0..10).map(|k| est(k, k as f64, k)).collect();
        changed[6].tau_pf_nm = f64::from_bits(6.0f64.to_bits() + 1);
        changed[8].tau_pf_nm = 0.0;
        let r = &compare(&a, &log(changed), &[Topic::Estimate])[0];
        assert!(!r.same());
        let d = r.first_difference.as_ref().unwrap();
        assert_eq!((d.seq, d.field.as_str()), (6, "tau_pf_nm"));
        assert_eq!(r.identical, 8);
        assert!(
            r.to_string()
                .contains("first difference at seq 6: tau_pf_nm = 6.0 vs 6.000000000000001")
        );
    }

    #[test]
    fn a_gap_inside_the_common_range_is_a_difference_a_shorter_run_is_not() {
        let a = log((0..10).map(|k| est(k, 1.0, 0)).collect());
        let shorter = log((0..8).map(|k| est(k, 1.0, 0)).collect());
        let r = &compare(&a, &shorter, &[Topic::Estimate])[0];
        assert!(r.same(), "{r}");
        assert_eq!(r.outside_overlap, 2);
        let gap = log((0..10)
            .filter(|k| *k != 4)
            .map(|k| est(k, 1.0, 0))
            .collect());
        let r = &compare(&a, &gap, &[Topic::Estimate])[0];
        assert_eq!(r.only_in_a, vec![4]);
        assert!(!r.same());
    }

    #[test]
    fn the_replayed_flag_is_not_a_difference() {
        let s = Sample {
            seq: 1,
            flags: sample_flags::STIMULATING,
            ..Sample::default()
        };
        let replayed = Sample {
            flags: s.flags | sample_flags::REPLAYED,
            ..s
        };
        let a = SessionLog {
            samples: vec![s],
            ..SessionLog::default()
        };
        let b = SessionLog {
            samples: vec![replayed],
            ..SessionLog::default()
        };
        assert!(compare(&a, &b, &[Topic::Sample])[0].same());
        let tripped = SessionLog {
            samples: vec![Sample {
                flags: replayed.flags | sample_flags::INTERLOCK_TRIPPED,
                ..s
            }],
            ..SessionLog::default()
        };
        assert!(!compare(&a, &tripped, &[Topic::Sample])[0].same());
    }
}
