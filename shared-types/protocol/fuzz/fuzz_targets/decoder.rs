//! Arbitrary bytes into both decoders: no panic, every non-empty frame accounted for once, and
//! every packet decoded re-encodes to a frame that decodes to the same packet.

#![no_main]

use libfuzzer_sys::fuzz_target;
use momac_protocol::{
    DELIMITER, DecodeError, Decoder, FromRobot, MAX_FRAME_BYTES, Message, Packet, ToRobot, encode,
};

fn check<M: Message + Eq>(data: &[u8]) {
    let mut decoder = Decoder::<M>::new();
    let mut results = 0u64;
    let mut ok = 0u64;
    decoder.feed(data, |result: Result<Packet<M>, DecodeError>| {
        results += 1;
        if let Ok(packet) = result {
            ok += 1;
            let mut wire = [0u8; MAX_FRAME_BYTES];
            let n = encode(&packet, &mut wire);
            assert_eq!(n, packet.msg.encoded_len());
            assert_eq!(wire[n - 1], DELIMITER);
            assert!(!wire[..n - 1].contains(&DELIMITER));
            let mut again = Decoder::<M>::new();
            let mut decoded = None;
            again.feed(&wire[..n], |r| {
                assert!(decoded.is_none(), "one frame gave two results");
                decoded = Some(r);
            });
            assert_eq!(decoded, Some(Ok(packet)));
        }
    });
    // One result per non-empty frame that a delimiter ended.
    let frames = data
        .split(|&b| b == DELIMITER)
        .rev()
        .skip(1) // after the last delimiter: not yet ended
        .filter(|s| !s.is_empty())
        .count() as u64;
    assert_eq!(results, frames);
    let counts = decoder.counts();
    assert_eq!(counts.frames_ok, ok);
    assert_eq!(counts.frames_ok + counts.bad_frames(), results);
}

fuzz_target!(|data: &[u8]| {
    check::<ToRobot>(data);
    check::<FromRobot>(data);
});
