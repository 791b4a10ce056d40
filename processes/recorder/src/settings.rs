//! Where the recording goes and how its files are written: the command line's choices as the
//! writer's options.

use std::path::{Path, PathBuf};
use std::time::Duration;

use momac_recording_file::SESSION_SUBDIR;
use momac_recording_file::writer::{Compression, WriterOptions};

/// When a new file starts (0: never, for each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rotation {
    /// When the current file reaches this many MB.
    pub after_mb: u64,
    /// After this many seconds.
    pub after_s: u64,
}

/// The folder of the recording files: the one given, else `SESSION/recording` in a launch
/// session, else `./recording`.
pub fn out_dir(given: Option<&Path>, session: Option<&Path>) -> PathBuf {
    match (given, session) {
        (Some(dir), _) => dir.to_owned(),
        (None, Some(s)) => s.join(SESSION_SUBDIR),
        (None, None) => PathBuf::from(SESSION_SUBDIR),
    }
}

/// The writer's options for `out`.
pub fn writer_options(
    out: &Path,
    compression: Compression,
    flush_every: Duration,
    rotation: Rotation,
) -> WriterOptions {
    let mut writer = WriterOptions::new(out);
    writer.compression = compression;
    writer.flush_every = flush_every;
    writer.rotate_bytes = (rotation.after_mb > 0).then_some(rotation.after_mb << 20);
    writer.rotate_after = (rotation.after_s > 0).then(|| Duration::from_secs(rotation.after_s));
    writer
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_never_rotates_and_sizes_are_mebibytes() {
        let out = Path::new("/tmp/rec");
        let never = writer_options(
            out,
            Compression::Zstd,
            Duration::from_millis(250),
            Rotation::default(),
        );
        assert_eq!((never.rotate_bytes, never.rotate_after), (None, None));
        assert_eq!(never.compression, Compression::Zstd);
        assert_eq!(never.flush_every, Duration::from_millis(250));
        assert_eq!(never.dir, out);
        let both = writer_options(
            out,
            Compression::Lz4,
            Duration::from_secs(1),
            Rotation {
                after_mb: 3,
                after_s: 60,
            },
        );
        assert_eq!(both.rotate_bytes, Some(3 * 1024 * 1024));
        assert_eq!(both.rotate_after, Some(Duration::from_secs(60)));
    }

    #[test]
    fn the_folder_is_the_given_one_else_the_sessions() {
        let s = Path::new("/runs/s1");
        assert_eq!(out_dir(Some(Path::new("/x")), Some(s)), PathBuf::from("/x"));
        assert_eq!(out_dir(None, Some(s)), PathBuf::from("/runs/s1/recording"));
        assert_eq!(out_dir(None, None), PathBuf::from("recording"));
    }
}
