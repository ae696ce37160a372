//! How a payload type appears as a channel outside the pipeline: in an MCAP recording and on the
//! live view's Foxglove WebSocket. Both take everything from here, so a layout made for a
//! recording (docs/foxglove-layout.json) works on the live stream unchanged: same topic, same
//! `ros2msg` schema, same CDR bytes.
//!
//! A payload is a flat `#[repr(C)]` struct with no padding, so its bytes after the 4-byte CDR
//! header `00 01 00 00` (little-endian plain CDR) are exactly what a ROS 2 CDR encoder would emit:
//! nothing is serialised field by field.

use super::{Calibration, Command, Estimate, Link, Message, Sample, Status};

/// CDR encapsulation header: little-endian plain CDR.
pub const CDR_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Schema encoding of every channel (ROS 2 `.msg` text).
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";

/// The channel topic of a payload type, for example `/fes/sample`. It does not carry the
/// session's namespace: a layout names the same topics in every session.
pub fn topic_of<M: Message>() -> String {
    format!("/fes/{}", M::TOPIC)
}

/// Everything a channel of `M` is declared with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSpec {
    /// [`topic_of`].
    pub topic: String,
    /// ROS 2 type name, for example `fes_msgs/msg/Sample`.
    pub schema_name: &'static str,
    /// [`SCHEMA_ENCODING`].
    pub schema_encoding: &'static str,
    /// The `.msg` text ([`Message::SCHEMA`]).
    pub schema: &'static str,
    /// [`MESSAGE_ENCODING`].
    pub message_encoding: &'static str,
}

impl ChannelSpec {
    pub fn of<M: Message>() -> Self {
        Self {
            topic: topic_of::<M>(),
            schema_name: M::SCHEMA_NAME,
            schema_encoding: SCHEMA_ENCODING,
            schema: M::SCHEMA,
            message_encoding: MESSAGE_ENCODING,
        }
    }
}

/// Writes `msg` as one CDR message into `out` (cleared first): the header, then the raw bytes.
/// `out` is reused from message to message, so a caller with a warm buffer never allocates.
pub fn encode_cdr<M: Message>(msg: &M, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&CDR_HEADER);
    out.extend_from_slice(msg.as_bytes());
}

/// Reads one CDR message written by [`encode_cdr`]; `None` if the header or the length is wrong.
pub fn decode_cdr<M: Message>(data: &[u8]) -> Option<M> {
    match data.split_at_checked(CDR_HEADER.len()) {
        Some((header, payload)) if header == CDR_HEADER => M::from_bytes(payload),
        _ => None,
    }
}

/// A message's log time: its publish stamp on the wall clock (ns since the Unix epoch), given
/// `wall_offset_ns` = wall clock minus monotonic clock ([`crate::clock::wall_offset_ns`]).
pub fn log_time_ns<M: Message>(msg: &M, wall_offset_ns: i64) -> u64 {
    (msg.t_publish_ns() as i64 + wall_offset_ns).max(0) as u64
}

/// A payload as a [`TopicVisitor`] sees it: a [`Message`], and with the `ipc` feature (which
/// `fes-runtime` turns on) also iceoryx2's `ZeroCopySend`, so that a visitor in a process can
/// open its ports; without it, a tool that only reads or writes files visits the same list.
#[cfg(feature = "ipc")]
pub trait Carried: Message + iceoryx2::prelude::ZeroCopySend {}
#[cfg(feature = "ipc")]
impl<M: Message + iceoryx2::prelude::ZeroCopySend> Carried for M {}
/// A payload as a [`TopicVisitor`] sees it (see the `ipc` feature's version).
#[cfg(not(feature = "ipc"))]
pub trait Carried: Message {}
#[cfg(not(feature = "ipc"))]
impl<M: Message> Carried for M {}

/// Something done once per payload type that leaves the pipeline (see [`visit_every_topic`]).
pub trait TopicVisitor {
    type Error;
    fn visit<M: Carried>(&mut self) -> Result<(), Self::Error>;
}

/// Calls `v` for every topic a session records and the live view serves, in a fixed order. A
/// new topic added here reaches both.
pub fn visit_every_topic<V: TopicVisitor>(v: &mut V) -> Result<(), V::Error> {
    v.visit::<Sample>()?;
    v.visit::<Estimate>()?;
    v.visit::<Command>()?;
    v.visit::<Calibration>()?;
    v.visit::<Status>()?;
    v.visit::<Link>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_is_the_header_then_the_raw_bytes() {
        let s = Sample {
            seq: 0x0102_0304_0506_0708,
            z_nm: -1.5,
            ..Sample::default()
        };
        let mut out = vec![0xff; 3];
        encode_cdr(&s, &mut out);
        assert_eq!(&out[..4], &[0, 1, 0, 0]);
        assert_eq!(&out[4..12], &0x0102_0304_0506_0708u64.to_le_bytes());
        assert_eq!(out.len(), 4 + std::mem::size_of::<Sample>());
        assert_eq!(decode_cdr::<Sample>(&out), Some(s));
        assert_eq!(decode_cdr::<Sample>(&out[1..]), None);
        let mut big_endian = out.clone();
        big_endian[1] = 0;
        assert_eq!(decode_cdr::<Sample>(&big_endian), None);
    }

    #[test]
    fn every_topic_is_visited_once_with_its_schema() {
        struct Specs(Vec<ChannelSpec>);
        impl TopicVisitor for Specs {
            type Error = ();
            fn visit<M: Carried>(&mut self) -> Result<(), ()> {
                self.0.push(ChannelSpec::of::<M>());
                Ok(())
            }
        }
        let mut specs = Specs(vec![]);
        visit_every_topic(&mut specs).unwrap();
        let topics: Vec<&str> = specs.0.iter().map(|s| s.topic.as_str()).collect();
        assert_eq!(
            topics,
            [
                "/fes/sample",
                "/fes/estimate",
                "/fes/command",
                "/fes/calibration",
                "/fes/status",
                "/fes/link"
            ]
        );
        assert_eq!(specs.0[0].schema_name, "fes_msgs/msg/Sample");
        assert!(specs.0.iter().all(|s| s.schema_encoding == "ros2msg"
            && s.message_encoding == "cdr"
            && s.schema.starts_with("uint64 seq\n")));
    }

    #[test]
    fn log_time_is_the_publish_stamp_on_the_wall_clock() {
        let s = Sample {
            t_publish_ns: 1_000,
            ..Sample::default()
        };
        assert_eq!(log_time_ns(&s, 500), 1_500);
        assert_eq!(log_time_ns(&s, -2_000), 0, "never before the epoch");
    }
}
