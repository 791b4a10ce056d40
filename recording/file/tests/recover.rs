//! Recovery of files a crash cut short: every message flushed before the cut comes back.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{Msg, channel_table, channels, chunk_compressions, metadata, read_all, write};
use momac_recording_file::recover::recovering_path;
use momac_recording_file::{
    Compression, Recording, Session, WriterOptions, is_complete, is_locked, recover,
    recover_incomplete_in,
};
use proptest::prelude::*;

/// A recording of `n` messages, flushed every `flush_every_n`, left unfinished: the file's
/// bytes as a crash would leave them at the end, the messages, and the file length after each
/// flush with how many messages were written before it.
struct Unfinished {
    bytes: Vec<u8>,
    written: Vec<Msg>,
    flush_points: Vec<(u64, usize)>,
}

fn unfinished(compression: Compression, n: u32, flush_every_n: u32) -> Unfinished {
    unfinished_in_chunks(compression, n, flush_every_n, 6 * 1024)
}

fn unfinished_in_chunks(
    compression: Compression,
    n: u32,
    flush_every_n: u32,
    chunk_bytes: u64,
) -> Unfinished {
    let dir = tempfile::tempdir().unwrap();
    let mut o = WriterOptions::new(dir.path());
    o.compression = compression;
    o.flush_every = Duration::from_secs(3600);
    o.chunk_bytes = chunk_bytes;
    let mut rec = Recording::create(o, channels(), metadata()).unwrap();
    let path = rec.current_path().to_owned();
    let len = |p: &Path| std::fs::metadata(p).unwrap().len();
    let mut flush_points = vec![(len(&path), 0)];
    let mut written = Vec::new();
    for i in 0..n {
        written.push(write(&mut rec, i));
        if (i + 1) % flush_every_n == 0 {
            rec.flush().unwrap();
            flush_points.push((len(&path), written.len()));
        }
    }
    // The bytes on disk now, as kill -9 would leave them (the open chunk is not there).
    let bytes = std::fs::read(&path).unwrap();
    assert!(!is_complete(&path).unwrap());
    // Dropping finishes the original in its temporary folder; the tests cut the copy.
    drop(rec);
    Unfinished {
        bytes,
        written,
        flush_points,
    }
}

fn cut_copy(dir: &Path, bytes: &[u8], len: usize) -> PathBuf {
    let p = dir.join("recording-000.mcap");
    std::fs::write(&p, &bytes[..len]).unwrap();
    p
}

#[test]
fn a_copy_taken_at_a_flush_point_recovers_every_message_in_each_compression() {
    for compression in Compression::ALL {
        // Chunks big enough that only the explicit flushes end them.
        let u = unfinished_in_chunks(compression, 300, 40, 1 << 20);
        let &(flushed_len, flushed_n) = u.flush_points.last().unwrap();
        assert_eq!(flushed_n, 280);
        assert_eq!(
            u.bytes.len() as u64,
            flushed_len,
            "nothing after the last flush"
        );
        let dir = tempfile::tempdir().unwrap();
        let p = cut_copy(dir.path(), &u.bytes, u.bytes.len());
        assert!(!is_complete(&p).unwrap());
        let report = recover(&p).unwrap();
        assert!(!report.already_complete);
        assert_eq!(report.messages, 280);
        assert_eq!(report.channels, channels().len());
        assert_eq!(report.metadata, metadata().len());
        assert_eq!(report.bytes_before, flushed_len);
        assert_eq!(report.bytes_after, std::fs::metadata(&p).unwrap().len());
        assert!(is_complete(&p).unwrap());
        assert!(!recovering_path(&p).exists());
        assert_eq!(read_all(&p), u.written[..280]);
        assert_eq!(Session::open(&p).unwrap().metadata().unwrap(), metadata());
        assert_eq!(channel_table(&p).len(), channels().len());
        let expected = if compression == Compression::None {
            ""
        } else {
            compression.name()
        };
        let comps = chunk_compressions(&p);
        assert!(
            !comps.is_empty() && comps.iter().all(|c| c == expected),
            "{comps:?}"
        );
    }
}

#[test]
fn a_file_with_no_messages_recovers_its_channels_and_metadata() {
    let u = unfinished(Compression::Lz4, 0, 1);
    let dir = tempfile::tempdir().unwrap();
    let p = cut_copy(dir.path(), &u.bytes, u.bytes.len());
    let report = recover(&p).unwrap();
    assert_eq!(report.messages, 0);
    assert_eq!(report.channels, channels().len());
    assert_eq!(report.metadata, metadata().len());
    assert!(is_complete(&p).unwrap());
    assert_eq!(Session::open(&p).unwrap().metadata().unwrap(), metadata());
}

#[test]
fn a_complete_file_is_left_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec =
        Recording::create(WriterOptions::new(dir.path()), channels(), metadata()).unwrap();
    for i in 0..50 {
        write(&mut rec, i);
    }
    let files = rec.finish().unwrap();
    let before = std::fs::read(&files[0]).unwrap();
    let report = recover(&files[0]).unwrap();
    assert!(report.already_complete);
    assert_eq!(report.messages, 50);
    assert_eq!(report.bytes_before, report.bytes_after);
    assert_eq!(std::fs::read(&files[0]).unwrap(), before);
}

#[test]
fn a_chunk_with_damaged_contents_is_dropped_and_reading_goes_on() {
    // One chunk per flush: 30 messages each.
    let u = unfinished_in_chunks(Compression::None, 90, 30, 1 << 20);
    // Flip a byte in the middle of the second flushed run: inside its chunk's payload.
    let (a, _) = u.flush_points[1];
    let (b, _) = u.flush_points[2];
    let mut bytes = u.bytes.clone();
    let mid = ((a + b) / 2) as usize;
    bytes[mid] ^= 0xff;
    let dir = tempfile::tempdir().unwrap();
    let p = cut_copy(dir.path(), &bytes, bytes.len());
    let report = recover(&p).unwrap();
    assert_eq!(report.dropped_chunks, 1);
    assert_eq!(report.messages, 60);
    let back = read_all(&p);
    assert_eq!(back[..30], u.written[..30]);
    assert_eq!(back[30..], u.written[60..90]);
}

#[test]
fn recover_incomplete_in_fixes_cut_files_and_skips_locked_and_complete_ones() {
    let dir = tempfile::tempdir().unwrap();
    // recording-000: complete.
    let mut rec =
        Recording::create(WriterOptions::new(dir.path()), channels(), metadata()).unwrap();
    write(&mut rec, 0);
    let complete = rec.finish().unwrap().remove(0);
    let complete_bytes = std::fs::read(&complete).unwrap();
    // recording-001: cut short.
    let u = unfinished_in_chunks(Compression::Lz4, 20, 10, 1 << 20);
    let cut = dir.path().join("recording-001.mcap");
    let mid = (u.flush_points[1].0 + u.flush_points[2].0) / 2;
    std::fs::write(&cut, &u.bytes[..mid as usize]).unwrap();
    // recording-002: being written.
    let mut live =
        Recording::create(WriterOptions::new(dir.path()), channels(), metadata()).unwrap();
    write(&mut live, 0);
    assert_eq!(live.current_path(), dir.path().join("recording-002.mcap"));
    assert!(is_locked(live.current_path()).unwrap());

    let results = recover_incomplete_in(dir.path());
    assert_eq!(results.len(), 1, "{results:?}");
    let report = results.into_iter().next().unwrap().unwrap();
    assert_eq!(report.path, cut);
    assert_eq!(report.messages, 10);
    assert!(is_complete(&cut).unwrap());
    assert_eq!(std::fs::read(&complete).unwrap(), complete_bytes);
    assert!(!is_complete(live.current_path()).unwrap());
    write(&mut live, 1);
    let live_files = live.finish().unwrap();
    assert_eq!(read_all(&live_files[0]).len(), 2);
}

#[test]
fn a_file_without_a_header_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("recording-000.mcap");
    std::fs::write(&p, b"").unwrap();
    let err = recover(&p).unwrap_err().to_string();
    assert!(err.contains("recording-000.mcap"), "{err}");
    std::fs::write(&p, b"\x89MCAP0\r\n\x01").unwrap();
    assert!(recover(&p).is_err());
    assert!(!is_complete(&p).unwrap());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Cut anywhere past the first flush: recovery gives a prefix of the written messages,
    /// exact, at least as long as what was flushed at or before the cut, in a complete file.
    #[test]
    fn a_cut_anywhere_keeps_every_message_flushed_before_it(
        compression in prop::sample::select(Compression::ALL.to_vec()),
        cut_frac in 0.0f64..=1.0,
    ) {
        let u = unfinished(compression, 150, 25);
        let first = u.flush_points[0].0 as usize;
        let cut = first + ((u.bytes.len() - first) as f64 * cut_frac) as usize;
        let flushed = u
            .flush_points
            .iter()
            .filter(|(len, _)| *len as usize <= cut)
            .map(|&(_, n)| n)
            .max()
            .unwrap_or(0);
        let dir = tempfile::tempdir().unwrap();
        let p = cut_copy(dir.path(), &u.bytes, cut);
        let report = recover(&p).unwrap();
        prop_assert!(is_complete(&p).unwrap());
        let back = read_all(&p);
        prop_assert_eq!(report.messages as usize, back.len());
        prop_assert!(back.len() >= flushed, "{} < {flushed}", back.len());
        prop_assert_eq!(&back[..], &u.written[..back.len()]);
        prop_assert_eq!(Session::open(&p).unwrap().metadata().unwrap(), metadata());
    }

    /// Cut anywhere at all, the header and channels included: recovery never panics, and what
    /// it makes is a complete file.
    #[test]
    fn a_cut_in_the_header_is_recovered_or_refused(cut_frac in 0.0f64..1.0) {
        let u = unfinished(Compression::Lz4, 10, 5);
        let first = u.flush_points[0].0 as usize;
        let cut = (first as f64 * cut_frac) as usize;
        let dir = tempfile::tempdir().unwrap();
        let p = cut_copy(dir.path(), &u.bytes, cut);
        if recover(&p).is_ok() {
            prop_assert!(is_complete(&p).unwrap());
            prop_assert!(read_all(&p).is_empty());
        }
    }
}

#[test]
fn a_whole_chunk_is_kept_when_only_its_index_was_cut() {
    let u = unfinished_in_chunks(Compression::Zstd, 20, 10, 1 << 20);
    assert_eq!(u.flush_points.last().unwrap().1, 20);
    let dir = tempfile::tempdir().unwrap();
    // The last bytes are the message index records that follow the last chunk.
    let p = cut_copy(dir.path(), &u.bytes, u.bytes.len() - 3);
    assert_eq!(recover(&p).unwrap().messages, 20);
    assert_eq!(read_all(&p), u.written);
}
