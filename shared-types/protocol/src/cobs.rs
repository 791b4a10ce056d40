//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999), our own small version.
//!
//! COBS rewrites a frame so that it contains no `0x00`; `0x00` then marks the end of a frame on
//! the line, and a receiver that lost its place (line noise, a reset mid-frame) is back in step
//! at the next `0x00`. The cost is one byte per 254 bytes of frame (plus one), so every frame
//! of this protocol (≤ 254 bytes) grows by exactly one byte.
//!
//! The encoded form is a sequence of blocks: a code byte `c` (1..=255) followed by `c − 1`
//! non-zero data bytes; every block with `c < 255` stands for its data followed by a `0x00`,
//! except the last block of the frame, whose zero is not part of the data. A block with
//! `c = 255` carries 254 data bytes and no zero.
//!
//! Encoding is here, a slice at a time; decoding is byte at a time inside
//! [`Decoder`](crate::Decoder), so that no frame is ever buffered twice.

/// The most bytes [`encode`] writes for `len` input bytes: one code byte per started block
/// of 254, at least one.
pub const fn max_encoded_len(len: usize) -> usize {
    len + len / 254 + 1
}

/// COBS-encodes `src` into the front of `dst` and returns the encoded length (no delimiter is
/// written). The output contains no `0x00`.
///
/// # Panics
///
/// If `dst` is shorter than [`max_encoded_len`]`(src.len())`. Inside this crate `dst` is
/// always a fixed array sized for the largest frame.
pub fn encode(src: &[u8], dst: &mut [u8]) -> usize {
    assert!(
        dst.len() >= max_encoded_len(src.len()),
        "COBS output buffer of {} bytes is too small for {} input bytes",
        dst.len(),
        src.len()
    );
    // `code_at` is where the current block's code byte goes, written once the block closes.
    let mut code_at = 0;
    let mut out = 1;
    let mut code: u8 = 1;
    for &byte in src {
        if code == 0xFF {
            // A full block (254 data bytes) implies no zero; open the next one only now that
            // more data follows, so that a frame ending on a full block needs no extra code.
            dst[code_at] = code;
            code_at = out;
            out += 1;
            code = 1;
        }
        if byte == 0 {
            dst[code_at] = code;
            code_at = out;
            out += 1;
            code = 1;
        } else {
            dst[out] = byte;
            out += 1;
            code += 1;
        }
    }
    dst[code_at] = code;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference decoder for the tests: a straightforward slice-at-a-time COBS decode.
    fn decode(src: &[u8]) -> Option<Vec<u8>> {
        let mut out = Vec::new();
        let mut i = 0;
        while i < src.len() {
            let code = src[i];
            if code == 0 {
                return None;
            }
            let end = i + usize::from(code);
            if end > src.len() {
                return None;
            }
            out.extend_from_slice(&src[i + 1..end]);
            i = end;
            if code != 0xFF && i < src.len() {
                out.push(0);
            }
        }
        Some(out)
    }

    fn enc(src: &[u8]) -> Vec<u8> {
        let mut dst = vec![0xAA; max_encoded_len(src.len())];
        let n = encode(src, &mut dst);
        dst.truncate(n);
        dst
    }

    #[test]
    fn published_examples() {
        // The examples of the COBS paper / Wikipedia's article.
        assert_eq!(enc(&[]), [0x01]);
        assert_eq!(enc(&[0x00]), [0x01, 0x01]);
        assert_eq!(enc(&[0x00, 0x00]), [0x01, 0x01, 0x01]);
        assert_eq!(enc(&[0x00, 0x11, 0x00]), [0x01, 0x02, 0x11, 0x01]);
        assert_eq!(
            enc(&[0x11, 0x22, 0x00, 0x33]),
            [0x03, 0x11, 0x22, 0x02, 0x33]
        );
        assert_eq!(
            enc(&[0x11, 0x22, 0x33, 0x44]),
            [0x05, 0x11, 0x22, 0x33, 0x44]
        );
        assert_eq!(
            enc(&[0x11, 0x00, 0x00, 0x00]),
            [0x02, 0x11, 0x01, 0x01, 0x01]
        );
    }

    #[test]
    fn long_runs_split_into_254_byte_blocks() {
        // Wikipedia's examples 5-7: 254 non-zero bytes end on a full block (no extra code);
        // 255 bytes open a second block.
        let src: Vec<u8> = (1..=254u8).collect();
        let e = enc(&src);
        assert_eq!(e.len(), 255);
        assert_eq!(e[0], 0xFF);
        assert_eq!(&e[1..], &src[..]);
        let src: Vec<u8> = (0..=254u8).collect();
        let e = enc(&src);
        assert_eq!(&e[..2], [0x01, 0xFF]);
        assert_eq!(e.len(), 256);
        let src: Vec<u8> = (1..=255u8).collect();
        let e = enc(&src);
        assert_eq!(e[0], 0xFF);
        assert_eq!(&e[255..], [0x02, 0xFF]);
        let src: Vec<u8> = (0..=255u8).cycle().take(1000).collect();
        let e = enc(&src);
        assert!(e.len() <= max_encoded_len(src.len()));
        assert_eq!(decode(&e).unwrap(), src);
    }

    #[test]
    fn round_trips_and_never_emits_zero() {
        let mut x = 0x9E37_79B9_u32;
        for len in 0..600 {
            let src: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    // Many zeros, so that short and long blocks both occur.
                    if x.is_multiple_of(5) { 0 } else { x as u8 }
                })
                .collect();
            let e = enc(&src);
            assert!(e.len() <= max_encoded_len(len), "len {len}");
            assert!(!e.contains(&0), "len {len}");
            assert_eq!(decode(&e).unwrap(), src, "len {len}");
        }
    }

    #[test]
    #[should_panic(expected = "too small")]
    fn short_output_buffer_is_refused() {
        let mut dst = [0u8; 3];
        encode(&[1, 2, 3], &mut dst);
    }
}
