//! The recording writer: round trips, rotation, file naming, locking.

mod common;

use std::time::Duration;

use common::{channel_table, channels, chunk_compressions, metadata, read_all, write};
use momac_recording_file::writer::file_path;
use momac_recording_file::{
    ChannelId, Compression, Recording, RecordingError, Session, WriterOptions, is_complete,
    is_locked, recover,
};

fn opts(dir: &std::path::Path, compression: Compression) -> WriterOptions {
    WriterOptions {
        compression,
        flush_every: Duration::from_secs(3600),
        ..WriterOptions::new(dir)
    }
}

#[test]
fn round_trip_in_every_compression() {
    for compression in Compression::ALL {
        let dir = tempfile::tempdir().unwrap();
        let mut o = opts(dir.path(), compression);
        o.chunk_bytes = 16 * 1024; // several chunks
        let mut rec = Recording::create(o, channels(), metadata()).unwrap();
        let written: Vec<_> = (0..500).map(|i| write(&mut rec, i)).collect();
        let payload: u64 = written.iter().map(|m| m.data.len() as u64).sum();
        assert_eq!(rec.bytes_written(), payload);
        let files = rec.finish().unwrap();
        assert_eq!(files, vec![file_path(dir.path(), "recording", 0)]);
        assert!(is_complete(&files[0]).unwrap());

        assert_eq!(read_all(dir.path()), written, "{compression}");
        let session = Session::open(dir.path()).unwrap();
        assert_eq!(session.metadata().unwrap(), metadata());
        let counts = session.counts().unwrap();
        for (k, ch) in channels().iter().enumerate() {
            let expected = written.iter().filter(|m| m.topic == ch.topic).count() as u64;
            assert_eq!(counts[&ch.topic], expected, "{} {k}", ch.topic);
        }
        let table = channel_table(&files[0]);
        for ch in channels() {
            assert_eq!(
                table[&ch.topic],
                (
                    ch.schema_name.clone(),
                    ch.schema_encoding.clone(),
                    ch.schema_data.clone(),
                    ch.message_encoding.clone()
                )
            );
        }
        let comps = chunk_compressions(&files[0]);
        assert!(comps.len() > 1, "{comps:?}");
        let expected = if compression == Compression::None {
            ""
        } else {
            compression.name()
        };
        assert!(comps.iter().all(|c| c == expected), "{comps:?}");
    }
}

#[test]
fn file_bytes_track_the_disk_and_compression_shrinks_files() {
    let mut sizes = Vec::new();
    for compression in [Compression::None, Compression::Zstd] {
        let dir = tempfile::tempdir().unwrap();
        let mut rec =
            Recording::create(opts(dir.path(), compression), channels(), metadata()).unwrap();
        let header_bytes = rec.file_bytes();
        assert!(header_bytes > 0);
        assert_eq!(
            header_bytes,
            std::fs::metadata(rec.current_path()).unwrap().len()
        );
        for i in 0..300 {
            write(&mut rec, i);
        }
        rec.flush().unwrap();
        let on_disk = std::fs::metadata(rec.current_path()).unwrap().len();
        assert_eq!(rec.file_bytes(), on_disk);
        assert!(on_disk > header_bytes);
        sizes.push((on_disk, rec.bytes_written()));
        rec.finish().unwrap();
    }
    let (none, payload) = sizes[0];
    assert!(none > payload, "uncompressed file holds every payload byte");
    assert!(sizes[1].0 < none, "zstd {sizes:?}");
}

#[test]
fn an_empty_recording_is_valid_and_keeps_its_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let rec =
        Recording::create(opts(dir.path(), Compression::Lz4), channels(), metadata()).unwrap();
    let files = rec.finish().unwrap();
    assert!(is_complete(&files[0]).unwrap());
    assert!(read_all(&files[0]).is_empty());
    assert_eq!(
        Session::open(&files[0]).unwrap().metadata().unwrap(),
        metadata()
    );
    assert_eq!(channel_table(&files[0]).len(), channels().len());
}

#[test]
fn rotation_by_size_makes_complete_files_holding_every_message_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let mut o = opts(dir.path(), Compression::Lz4);
    o.chunk_bytes = 8 * 1024;
    o.rotate_bytes = Some(40 * 1024);
    let mut rec = Recording::create(o, channels(), metadata()).unwrap();
    let written: Vec<_> = (0..1000).map(|i| write(&mut rec, i)).collect();
    let files = rec.finish().unwrap();
    assert!(files.len() >= 4, "{files:?}");
    for (k, f) in files.iter().enumerate() {
        assert_eq!(f, &file_path(dir.path(), "recording", k as u32));
        assert!(is_complete(f).unwrap(), "{}", f.display());
        assert_eq!(Session::open(f).unwrap().metadata().unwrap(), metadata());
        assert_eq!(channel_table(f).len(), channels().len());
        assert!(!read_all(f).is_empty());
        // The target plus the summary and one message at most.
        let len = std::fs::metadata(f).unwrap().len();
        assert!(len < 40 * 1024 + 8 * 1024, "{}: {len}", f.display());
    }
    assert_eq!(read_all(dir.path()), written);
}

#[test]
fn rotation_by_duration() {
    let dir = tempfile::tempdir().unwrap();
    let mut o = opts(dir.path(), Compression::Zstd);
    o.rotate_after = Some(Duration::from_millis(40));
    let mut rec = Recording::create(o, channels(), metadata()).unwrap();
    let mut written = Vec::new();
    for i in 0..12 {
        written.push(write(&mut rec, i));
        if i % 4 == 3 {
            std::thread::sleep(Duration::from_millis(60));
        }
    }
    let files = rec.finish().unwrap();
    assert_eq!(files.len(), 3, "{files:?}");
    for f in &files {
        assert!(is_complete(f).unwrap());
        assert_eq!(read_all(f).len(), 4);
    }
    assert_eq!(read_all(dir.path()), written);
}

#[test]
fn a_new_recording_continues_in_a_new_file() {
    let dir = tempfile::tempdir().unwrap();
    let first = {
        let mut rec =
            Recording::create(opts(dir.path(), Compression::Lz4), channels(), metadata()).unwrap();
        write(&mut rec, 0);
        rec.finish().unwrap()
    };
    let before = std::fs::read(&first[0]).unwrap();
    let mut rec =
        Recording::create(opts(dir.path(), Compression::Lz4), channels(), metadata()).unwrap();
    assert_eq!(rec.current_path(), file_path(dir.path(), "recording", 1));
    write(&mut rec, 1);
    let second = rec.finish().unwrap();
    assert_eq!(second, vec![file_path(dir.path(), "recording", 1)]);
    assert_eq!(std::fs::read(&first[0]).unwrap(), before, "untouched");
    assert_eq!(read_all(dir.path()).len(), 2);
}

#[test]
fn the_open_file_is_locked_until_finished() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec =
        Recording::create(opts(dir.path(), Compression::Lz4), channels(), metadata()).unwrap();
    write(&mut rec, 0);
    let path = rec.current_path().to_owned();
    assert!(is_locked(&path).unwrap());
    assert!(!is_complete(&path).unwrap());
    assert!(matches!(recover(&path), Err(RecordingError::Locked { .. })));
    rec.finish().unwrap();
    assert!(!is_locked(&path).unwrap());
    assert!(is_complete(&path).unwrap());
}

#[test]
fn rotation_releases_the_old_files_lock() {
    let dir = tempfile::tempdir().unwrap();
    let mut o = opts(dir.path(), Compression::Lz4);
    o.rotate_bytes = Some(1);
    let mut rec = Recording::create(o, channels(), metadata()).unwrap();
    write(&mut rec, 0);
    write(&mut rec, 1);
    assert_eq!(rec.files().len(), 2);
    assert!(!is_locked(&rec.files()[0]).unwrap());
    assert!(is_complete(&rec.files()[0]).unwrap());
    assert!(is_locked(rec.current_path()).unwrap());
}

#[test]
fn drop_finishes_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = {
        let mut rec =
            Recording::create(opts(dir.path(), Compression::Lz4), channels(), metadata()).unwrap();
        for i in 0..10 {
            write(&mut rec, i);
        }
        rec.current_path().to_owned()
    };
    assert!(is_complete(&path).unwrap());
    assert!(!is_locked(&path).unwrap());
    assert_eq!(read_all(&path).len(), 10);
}

#[test]
fn writes_flush_once_flush_every_has_passed() {
    let dir = tempfile::tempdir().unwrap();
    let mut o = opts(dir.path(), Compression::Lz4);
    o.flush_every = Duration::from_millis(30);
    let mut rec = Recording::create(o, channels(), metadata()).unwrap();
    let header_bytes = rec.file_bytes();
    write(&mut rec, 0);
    assert_eq!(rec.file_bytes(), header_bytes, "held in the open chunk");
    std::thread::sleep(Duration::from_millis(40));
    write(&mut rec, 1);
    assert!(rec.file_bytes() > header_bytes, "flushed by the write");
    let path = rec.current_path().to_owned();
    let copy = dir.path().join("copy.mcap");
    std::fs::copy(&path, &copy).unwrap();
    let report = recover(&copy).unwrap();
    assert_eq!(report.messages, 2);
}

#[test]
fn an_unknown_channel_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut rec =
        Recording::create(opts(dir.path(), Compression::Lz4), channels(), metadata()).unwrap();
    let err = rec.write(ChannelId(7), 0, 0, 0, b"x").unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("recording-000.mcap") && text.contains('7'),
        "{text}"
    );
    write(&mut rec, 0);
    assert_eq!(rec.finish().unwrap().len(), 1);
}
