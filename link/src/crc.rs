//! CRC-32C (Castagnoli), the checksum of every frame.
//!
//! Poly 0x1EDC6F41 (reflected 0x82F63B78), init 0xFFFFFFFF, reflected in and out, xorout
//! 0xFFFFFFFF; check value of `"123456789"` is 0xE3069283. Castagnoli rather than the zlib CRC-32
//! because its Hamming distance is larger at our frame lengths: every error of up to 5 bits in a
//! frame of this size is detected (Koopman), where zlib's polynomial guarantees 4.

use ::crc::{CRC_32_ISCSI, Crc};

/// The table-driven (256 entries, 1 KiB of flash) CRC-32C engine.
const CASTAGNOLI: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// The CRC-32C of `bytes`.
pub fn crc32c(bytes: &[u8]) -> u32 {
    CASTAGNOLI.checksum(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn empty_input_is_zero() {
        // init 0xFFFFFFFF xor-ed out again.
        assert_eq!(crc32c(b""), 0);
    }
}
