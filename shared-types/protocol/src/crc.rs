//! CRC-16/CCITT-FALSE, the frame check of every packet.
//!
//! Parameters (the Rocksoft model, as the CRC catalogue lists them): width 16, polynomial
//! `0x1021`, initial value `0xFFFF`, input and output not reflected, final XOR `0x0000`; check
//! value (the CRC of the ASCII bytes `123456789`) `0x29B1`. Chosen because it is the CRC every
//! small microcontroller library has (the PIC's application notes give it, bit-wise and
//! table-driven), it detects every burst error up to 16 bits and every odd number of bit errors
//! in frames of our length, and it costs two bytes.

/// The generator polynomial, `x¹⁶ + x¹² + x⁵ + 1`.
pub const POLY: u16 = 0x1021;

/// The register's initial value.
pub const INIT: u16 = 0xFFFF;

/// The CRC of the nine ASCII bytes `123456789` (the catalogue's check value).
pub const CHECK: u16 = 0x29B1;

/// The byte-at-a-time table, built at compile time from [`POLY`]: no start-up work, no
/// allocation, 512 bytes of read-only data.
const TABLE: [u16; 256] = {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ POLY
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// CRC-16/CCITT-FALSE of `data`.
///
/// ```
/// assert_eq!(momac_protocol::crc16(b"123456789"), momac_protocol::crc::CHECK);
/// ```
pub fn crc16(data: &[u8]) -> u16 {
    data.iter().fold(INIT, |crc, &byte| {
        (crc << 8) ^ TABLE[usize::from((crc >> 8) as u8 ^ byte)]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bit-wise definition, one shift per bit: what the table must reproduce.
    fn crc16_bitwise(data: &[u8]) -> u16 {
        let mut crc = INIT;
        for &byte in data {
            crc ^= u16::from(byte) << 8;
            for _ in 0..8 {
                crc = if crc & 0x8000 != 0 {
                    (crc << 1) ^ POLY
                } else {
                    crc << 1
                };
            }
        }
        crc
    }

    #[test]
    fn check_value_of_123456789_is_0x29b1() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        assert_eq!(CHECK, 0x29B1);
    }

    #[test]
    fn empty_input_is_the_initial_value() {
        assert_eq!(crc16(&[]), 0xFFFF);
    }

    #[test]
    fn table_matches_the_bitwise_definition() {
        // Every single byte, and a deterministic pseudo-random 4 KiB stream.
        for byte in 0..=255u8 {
            assert_eq!(crc16(&[byte]), crc16_bitwise(&[byte]), "byte {byte:#04x}");
        }
        let mut x = 0x2545_F491_u32;
        let data: Vec<u8> = (0..4096)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                x as u8
            })
            .collect();
        for len in [0, 1, 2, 31, 51, 4096] {
            assert_eq!(
                crc16(&data[..len]),
                crc16_bitwise(&data[..len]),
                "len {len}"
            );
        }
    }

    #[test]
    fn any_single_bit_flip_changes_the_crc() {
        let frame = *b"\x02\x07\x00some body bytes of a frame";
        let good = crc16(&frame);
        for i in 0..frame.len() * 8 {
            let mut bad = frame;
            bad[i / 8] ^= 1 << (i % 8);
            assert_ne!(crc16(&bad), good, "bit {i}");
        }
    }
}
