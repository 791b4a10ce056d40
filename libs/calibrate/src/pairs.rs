//! Finding the left/right image pairs on disk.
//!
//! Two layouts, as calibration images are usually saved:
//!
//! - two folders, one per camera ([`pairs_from_dirs`]): images pair up by name once the words
//!   `left`/`right` are taken out (`left/img_07.png` ↔ `right/img_07.png`,
//!   `l/left07.png` ↔ `r/right07.png`);
//! - one folder ([`pairs_in_dir`]) holding `left*` and `right*` files, as Bouguet's toolbox
//!   names them (`left01.jpg` ↔ `right01.jpg`).
//!
//! An image without its partner is not silently dropped: it is listed as a [`Rejected`] pair.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::{CalibrateError, Rejected};

/// Image file extensions that are looked at (what OpenCV's `imread` reads on Debian).
pub const IMAGE_EXTENSIONS: &[&str] = &[
    "png", "jpg", "jpeg", "bmp", "tif", "tiff", "pgm", "ppm", "pbm", "webp",
];

/// One left/right pair of calibration images.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImagePair {
    /// A name for messages: the shared part of the two file names.
    pub name: String,
    /// The left camera's image.
    pub left: PathBuf,
    /// The right camera's image.
    pub right: PathBuf,
}

/// The pairs found, in name order, and the images that have no partner.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FoundPairs {
    /// Complete pairs.
    pub pairs: Vec<ImagePair>,
    /// Images without a partner, with the reason.
    pub unpaired: Vec<Rejected>,
}

fn images_in(dir: &Path) -> Result<Vec<PathBuf>, CalibrateError> {
    let io = |e: std::io::Error| CalibrateError::Io {
        path: dir.to_path_buf(),
        message: e.to_string(),
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let is_image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if is_image && path.is_file() {
            out.push(path);
        }
    }
    Ok(out)
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The pairing key of a file name: its stem, lower-cased, without the words `left`/`right`.
fn key(stem: &str) -> String {
    stem.to_ascii_lowercase()
        .replacen("left", "", 1)
        .replacen("right", "", 1)
}

fn pair_up(
    left: Vec<PathBuf>,
    right: Vec<PathBuf>,
    describe: &str,
) -> Result<FoundPairs, CalibrateError> {
    let mut lefts = BTreeMap::new();
    for path in left {
        let k = key(&stem(&path));
        if let Some(previous) = lefts.insert(k.clone(), path.clone()) {
            return Err(CalibrateError::Ambiguous(format!(
                "{} and {} both pair as `{k}`",
                previous.display(),
                path.display()
            )));
        }
    }
    let mut rights = BTreeMap::new();
    for path in right {
        let k = key(&stem(&path));
        if let Some(previous) = rights.insert(k.clone(), path.clone()) {
            return Err(CalibrateError::Ambiguous(format!(
                "{} and {} both pair as `{k}`",
                previous.display(),
                path.display()
            )));
        }
    }
    if lefts.is_empty() && rights.is_empty() {
        return Err(CalibrateError::NoImages(describe.to_owned()));
    }
    let mut found = FoundPairs::default();
    for (k, l) in &lefts {
        match rights.get(k) {
            Some(r) => found.pairs.push(ImagePair {
                name: pair_name(k, l),
                left: l.clone(),
                right: r.clone(),
            }),
            None => found.unpaired.push(Rejected {
                name: pair_name(k, l),
                reason: format!("{}: no right image pairs with it", l.display()),
            }),
        }
    }
    for (k, r) in &rights {
        if !lefts.contains_key(k) {
            found.unpaired.push(Rejected {
                name: pair_name(k, r),
                reason: format!("{}: no left image pairs with it", r.display()),
            });
        }
    }
    Ok(found)
}

fn pair_name(key: &str, path: &Path) -> String {
    let trimmed = key.trim_matches(|c: char| c == '_' || c == '-' || c == '.' || c == ' ');
    if trimmed.is_empty() {
        stem(path)
    } else {
        trimmed.to_owned()
    }
}

/// Pairs the images of a left folder with those of a right folder (see the module doc).
///
/// # Errors
///
/// [`CalibrateError::Io`] if a folder cannot be read, [`CalibrateError::NoImages`] if neither
/// holds an image, [`CalibrateError::Ambiguous`] if two files of one folder pair alike.
pub fn pairs_from_dirs(left_dir: &Path, right_dir: &Path) -> Result<FoundPairs, CalibrateError> {
    pair_up(
        images_in(left_dir)?,
        images_in(right_dir)?,
        &format!(
            "no image ({}) in {} or {}",
            IMAGE_EXTENSIONS.join(", "),
            left_dir.display(),
            right_dir.display()
        ),
    )
}

/// Pairs `left*` with `right*` images of one folder (see the module doc); other images are
/// listed as unpaired.
///
/// # Errors
///
/// As [`pairs_from_dirs`].
pub fn pairs_in_dir(dir: &Path) -> Result<FoundPairs, CalibrateError> {
    let (mut left, mut right, mut other) = (Vec::new(), Vec::new(), Vec::new());
    for path in images_in(dir)? {
        let s = stem(&path).to_ascii_lowercase();
        if s.starts_with("left") {
            left.push(path);
        } else if s.starts_with("right") {
            right.push(path);
        } else {
            other.push(path);
        }
    }
    let mut found = pair_up(
        left,
        right,
        &format!("no left*/right* image in {}", dir.display()),
    )?;
    for path in other {
        found.unpaired.push(Rejected {
            name: stem(&path),
            reason: format!(
                "{}: name starts with neither `left` nor `right`",
                path.display()
            ),
        });
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("momac-calib-pairs-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn touch(path: &Path) {
        std::fs::write(path, b"x").unwrap();
    }

    #[test]
    fn one_folder_pairs_left_with_right_and_lists_the_rest() {
        let d = dir("one");
        for f in [
            "left01.png",
            "right01.png",
            "left02.png",
            "right02.png",
            "left03.png",
            "notes.png",
            "readme.txt",
        ] {
            touch(&d.join(f));
        }
        let found = pairs_in_dir(&d).unwrap();
        let names: Vec<_> = found.pairs.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["01", "02"]);
        assert_eq!(found.pairs[1].right, d.join("right02.png"));
        assert_eq!(found.unpaired.len(), 2);
        assert!(
            found
                .unpaired
                .iter()
                .any(|r| r.reason.contains("left03.png: no right image"))
        );
        assert!(
            found
                .unpaired
                .iter()
                .any(|r| r.reason.contains("notes.png: name starts with neither"))
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn two_folders_pair_by_name() {
        let (l, r) = (dir("two-l"), dir("two-r"));
        for f in ["img_1.png", "img_2.PNG"] {
            touch(&l.join(f));
        }
        for f in ["img_2.PNG", "img_1.png", "img_3.png"] {
            touch(&r.join(f));
        }
        let found = pairs_from_dirs(&l, &r).unwrap();
        assert_eq!(found.pairs.len(), 2);
        assert_eq!(found.pairs[0].left, l.join("img_1.png"));
        assert_eq!(found.pairs[0].right, r.join("img_1.png"));
        assert_eq!(found.unpaired.len(), 1);
        assert!(found.unpaired[0].reason.contains("no left image"));
        let empty = dir("two-empty");
        assert!(matches!(
            pairs_from_dirs(&empty, &empty),
            Err(CalibrateError::NoImages(_))
        ));
        assert!(matches!(
            pairs_from_dirs(&empty.join("missing"), &empty),
            Err(CalibrateError::Io { .. })
        ));
        for d in [l, r, empty] {
            std::fs::remove_dir_all(&d).unwrap();
        }
    }
}
