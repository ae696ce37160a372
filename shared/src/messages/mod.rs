//! Fixed-layout payloads, one module per direction of flow.
//!
//! Every payload is `#[repr(C)]`, `Copy`, ordered largest field first and free of implicit padding
//! (`bytemuck::Pod` refuses to derive otherwise), so that
//! - iceoryx2 can move it through shared memory without serialising (`ZeroCopySend`), and
//! - the recorder can write its raw bytes behind a 4-byte CDR header and ROS 2 tools read them.
//!
//! Each type name carries a version (`fes::SampleV1`). Bump it, and add a line of history to the
//! type's doc comment, whenever the layout changes: iceoryx2 then refuses to connect old and new
//! peers instead of letting them misread each other.
//!
//! Every payload starts with the same header:
//! - `seq`: tick index k of the sample this message belongs to,
//! - `t_sample_ns`: `CLOCK_MONOTONIC` when acquisition sensed tick k,
//! - `t_publish_ns`: `CLOCK_MONOTONIC` when this message was published.
//!
//! The latency of any hop is then a subtraction of two stamps.

mod acquisition_link;
mod acquisition_to_all;
mod controller_to_acquisition;
mod estimator_to_controller;
mod every_process_to_launcher;

pub mod channel;

pub use acquisition_link::{Link, link_flags};
pub use acquisition_to_all::{Sample, sample_flags};
pub use controller_to_acquisition::{Command, Mode, command_flags};
pub use estimator_to_controller::{Calibration, Estimate, estimate_flags};
pub use every_process_to_launcher::{HOPS, Hop, Process, Status, status_flags};

use bytemuck::Pod;

/// Every topic, in the order of `Status::foreign` (foreign messages dropped per topic).
pub const TOPICS: [&str; 6] = [
    "sample",
    "command",
    "estimate",
    "calibration",
    "status",
    "link",
];

/// What every payload shares: its header, its iceoryx2 type name and its ROS 2 schema.
pub trait Message: Pod + std::fmt::Debug + Default + Send + 'static {
    /// Last path element of the topic, for example `sample` in `fes/sample`.
    const TOPIC: &'static str;
    /// ROS 2 type name used as the MCAP schema name, for example `fes_msgs/msg/Sample`.
    const SCHEMA_NAME: &'static str;
    /// ROS 2 `.msg` text, one `type name` per line, in field order. It must describe exactly the
    /// `#[repr(C)]` layout: a unit test checks sizes and order against the struct.
    const SCHEMA: &'static str;

    /// Messages kept for subscribers that join late (1 for the calibration).
    const HISTORY: usize;

    fn seq(&self) -> u64;
    fn t_sample_ns(&self) -> u64;
    fn t_publish_ns(&self) -> u64;
    fn set_t_publish_ns(&mut self, t_ns: u64);

    /// The payload's raw bytes, as the recorder writes them after the CDR header.
    fn as_bytes(&self) -> &[u8] {
        bytemuck::bytes_of(self)
    }

    /// Reads a payload back from raw bytes (any alignment); `None` if the length is wrong.
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        (bytes.len() == std::mem::size_of::<Self>()).then(|| bytemuck::pod_read_unaligned(bytes))
    }
}

/// Implements the header accessors of [`Message`] for a struct whose first fields are the header.
macro_rules! impl_message {
    ($ty:ty, topic = $topic:literal, history = $history:literal, schema_name = $schema_name:literal, schema = $schema:expr) => {
        impl $crate::messages::Message for $ty {
            const TOPIC: &'static str = $topic;
            const HISTORY: usize = $history;
            const SCHEMA_NAME: &'static str = $schema_name;
            const SCHEMA: &'static str = $schema;
            fn seq(&self) -> u64 {
                self.seq
            }
            fn t_sample_ns(&self) -> u64 {
                self.t_sample_ns
            }
            fn t_publish_ns(&self) -> u64 {
                self.t_publish_ns
            }
            fn set_t_publish_ns(&mut self, t_ns: u64) {
                self.t_publish_ns = t_ns;
            }
        }
        const _: () = {
            assert!(core::mem::offset_of!($ty, seq) == 0);
            assert!(core::mem::offset_of!($ty, t_sample_ns) == 8);
            assert!(core::mem::offset_of!($ty, t_publish_ns) == 16);
            assert!(core::mem::align_of::<$ty>() == 8);
        };
    };
}
pub(crate) use impl_message;

#[cfg(test)]
mod tests {
    use super::*;

    /// `Status::foreign` is indexed by `TOPICS`: every message's topic is there, once.
    #[test]
    fn topics_lists_every_message_once() {
        let all = [
            Sample::TOPIC,
            Command::TOPIC,
            Estimate::TOPIC,
            Calibration::TOPIC,
            Status::TOPIC,
            Link::TOPIC,
        ];
        let mut listed = TOPICS.to_vec();
        listed.sort_unstable();
        let mut all = all.to_vec();
        all.sort_unstable();
        assert_eq!(listed, all);
        assert_eq!(Status::default().foreign.len(), TOPICS.len());
    }

    /// Size in bytes of a ROS 2 primitive, or of a fixed array of them.
    fn ros_size(ty: &str) -> usize {
        let (base, count) = match ty.split_once('[') {
            Some((base, rest)) => (base, rest.trim_end_matches(']').parse::<usize>().unwrap()),
            None => (ty, 1),
        };
        let unit = match base {
            "uint64" | "int64" | "float64" => 8,
            "uint32" | "int32" | "float32" => 4,
            "uint16" | "int16" => 2,
            "uint8" | "int8" => 1,
            other => panic!("type {other} has no fixed CDR size"),
        };
        unit * count
    }

    /// The schema, laid out with CDR alignment counted from the payload's first byte, must end
    /// exactly where the struct ends and never need padding (the recorder writes raw bytes).
    fn check_schema<M: Message>() {
        let mut offset = 0;
        for line in M::SCHEMA.lines().filter(|l| !l.trim().is_empty()) {
            let (ty, name) = line.trim().split_once(' ').unwrap();
            let base = ty.split('[').next().unwrap();
            let align = ros_size(base);
            assert_eq!(
                offset % align,
                0,
                "{}: field {name} would need CDR padding",
                M::SCHEMA_NAME
            );
            offset += ros_size(ty);
        }
        assert_eq!(
            offset,
            std::mem::size_of::<M>(),
            "{}: schema and struct differ in size",
            M::SCHEMA_NAME
        );
        assert!(M::SCHEMA.starts_with("uint64 seq\nuint64 t_sample_ns\nuint64 t_publish_ns\n"));
    }

    #[test]
    fn schemas_describe_the_layouts() {
        check_schema::<Sample>();
        check_schema::<Estimate>();
        check_schema::<Command>();
        check_schema::<Calibration>();
        check_schema::<Status>();
        check_schema::<Link>();
    }

    #[test]
    fn bytes_round_trip_bit_for_bit() {
        let s = Sample {
            seq: u64::MAX,
            z_nm: -0.0,
            tau_fes_true_nm: f64::NAN,
            flags: 7,
            ..Default::default()
        };
        let back = Sample::from_bytes(s.as_bytes()).unwrap();
        assert_eq!(back.seq, u64::MAX);
        assert_eq!(back.z_nm.to_bits(), (-0.0f64).to_bits());
        assert_eq!(back.tau_fes_true_nm.to_bits(), f64::NAN.to_bits());
        assert_eq!(back.flags, 7);
        assert!(Sample::from_bytes(&s.as_bytes()[1..]).is_none());
    }
}
