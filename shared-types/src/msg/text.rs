//! Fixed-capacity UTF-8 text inside plain-data messages: zero padded, cut at a character
//! boundary, and read back as `"?"` when a misbehaving peer wrote bytes that are not UTF-8.

/// `text` in `N` bytes, zero padded, cut at a character boundary to fit.
pub fn pack<const N: usize>(text: &str) -> [u8; N] {
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let mut bytes = [0u8; N];
    bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
    bytes
}

/// The text of zero-padded `bytes`; `"?"` when they are not UTF-8.
pub fn unpack(bytes: &[u8]) -> &str {
    let len = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    std::str::from_utf8(&bytes[..len]).unwrap_or("?")
}

/// Whether `text` fits `N` bytes whole (no cut).
pub const fn fits<const N: usize>(text: &str) -> bool {
    text.len() <= N
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_cut_at_a_character_boundary_and_bad_bytes_read_as_a_question_mark() {
        let b: [u8; 4] = pack("abé!");
        assert_eq!(unpack(&b), "abé");
        let b: [u8; 3] = pack("abé");
        assert_eq!(unpack(&b), "ab");
        assert_eq!(unpack(&[0xff, 0xfe, 0]), "?");
        assert_eq!(unpack(&pack::<8>("")), "");
        assert!(fits::<3>("abc") && !fits::<2>("abc"));
    }
}
