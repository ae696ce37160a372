//! `Link`: acquisition to the recorder and the launcher, when the device is a board behind the
//! serial link: who the board is (from the handshake) and what the link has seen so far.
//! Published once after the handshake, every second, and once more at shutdown (flag FINAL).

use bytemuck::{Pod, Zeroable};
#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use super::impl_message;

/// Bits of [`Link::flags`].
pub mod link_flags {
    /// The last report of the session: acquisition has stopped, the counts are final.
    pub const FINAL: u32 = 1 << 0;
    /// The board is emulated (on the PC or under QEMU), not silicon.
    pub const EMULATED: u32 = 1 << 1;
}

/// The board and its link's statistics.
///
/// Counts are totals since the handshake. The host decoder's counts are what the PC rejected of
/// the board's stream; the board's counts (from its latest Reading) what it rejected of ours.
/// `turnaround_*` is the time from a Reading's arrival at the PC to the Drive that answered it
/// being written (the host's share of the 10 ms budget); the wire's own round trip needs the
/// board's clock and is measured by `fes-bench link` (docs/latency.md).
///
/// History: V1, first layout.
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("fes::LinkV1"))]
#[repr(C)]
pub struct Link {
    /// Tick of the latest Reading.
    pub seq: u64,
    pub t_sample_ns: u64,
    pub t_publish_ns: u64,
    /// Board time of the latest Reading (us since boot).
    pub t_board_us: u64,
    /// Readings received.
    pub readings: u64,
    /// Readings that never arrived (gaps in their seq).
    pub lost_never_arrived: u64,
    /// Readings that arrived but were superseded before the loop read them (a late loop).
    pub lost_superseded: u64,
    /// Readings that showed the board had not accepted a Drive for the tick before (it ran the
    /// tick on its previous drive).
    pub board_missed_drives: u64,
    pub host_crc_errors: u64,
    /// COBS, length, kind and value errors of the host decoder.
    pub host_framing_errors: u64,
    pub host_resyncs: u64,
    pub nacks: u64,
    pub board_crc_errors: u64,
    pub board_framing_errors: u64,
    pub board_drives_accepted: u64,
    pub board_drives_rejected: u64,
    pub turnaround_p50_ns: u64,
    pub turnaround_p999_ns: u64,
    pub turnaround_max_ns: u64,
    pub protocol_version: u32,
    /// Major, minor, patch in the low three bytes (0x00MMmmpp).
    pub firmware_version: u32,
    /// `fes_link::BoardKind` as its wire value.
    pub board_kind: u32,
    pub pw_ceiling_us: u32,
    pub link_watchdog_ms: u32,
    /// [`link_flags`] bits.
    pub flags: u32,
}

impl_message!(
    Link,
    topic = "link",
    history = 1,
    schema_name = "fes_msgs/msg/Link",
    schema = "uint64 seq
uint64 t_sample_ns
uint64 t_publish_ns
uint64 t_board_us
uint64 readings
uint64 lost_never_arrived
uint64 lost_superseded
uint64 board_missed_drives
uint64 host_crc_errors
uint64 host_framing_errors
uint64 host_resyncs
uint64 nacks
uint64 board_crc_errors
uint64 board_framing_errors
uint64 board_drives_accepted
uint64 board_drives_rejected
uint64 turnaround_p50_ns
uint64 turnaround_p999_ns
uint64 turnaround_max_ns
uint32 protocol_version
uint32 firmware_version
uint32 board_kind
uint32 pw_ceiling_us
uint32 link_watchdog_ms
uint32 flags
"
);

impl Link {
    /// Readings lost either way.
    pub fn lost(&self) -> u64 {
        self.lost_never_arrived + self.lost_superseded
    }

    /// `major.minor.patch` of the firmware.
    pub fn firmware(&self) -> String {
        let v = self.firmware_version;
        format!("{}.{}.{}", (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF)
    }
}

const _: () = assert!(core::mem::size_of::<Link>() == 19 * 8 + 6 * 4);
