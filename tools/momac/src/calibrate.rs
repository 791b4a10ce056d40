//! `momac calibrate`: parse → find pairs → calibrate (progress on stderr) → write the rig
//! file → summary on stdout.

use std::path::PathBuf;

use anyhow::{Context, anyhow};
use momac_calibrate::{Board, CalibrateError, CalibrateOptions, FoundPairs, Progress};

use momac_harness::Failure;

/// Arguments of `momac calibrate`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["left", "pairs"])))]
pub(crate) struct Args {
    /// Folder of the left camera's images (pairs with --right by file name, the words
    /// left/right ignored).
    #[arg(long, value_name = "DIR", requires = "right")]
    left: Option<PathBuf>,
    /// Folder of the right camera's images.
    #[arg(long, value_name = "DIR", requires = "left")]
    right: Option<PathBuf>,
    /// One folder of left*/right* images (Bouguet's naming: left01.png, right01.png, ...).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["left", "right"])]
    pairs: Option<PathBuf>,
    /// Board size in INNER corners, COLSxROWS (a board of 10x7 squares is 9x6).
    #[arg(long, value_name = "COLSxROWS")]
    board: String,
    /// Side of one square, mm (the stereo translation comes out in these units).
    #[arg(long, value_name = "MM")]
    square_mm: f64,
    /// The rig file to write.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Image size every image must have, WxH; default: the first image's.
    #[arg(long, value_name = "WxH")]
    image_size: Option<String>,
    /// Fewest usable pairs (board found in both images).
    #[arg(long, value_name = "N", default_value_t = 8)]
    min_pairs: usize,
    /// Copy the camera's mounting on the arm (eq 7.22, arm_from_left) from this rig file;
    /// default: the thesis's. A checkerboard does not measure it.
    #[arg(long, value_name = "RIG")]
    mount_from: Option<PathBuf>,
    /// Hold each camera's own calibration in the stereo step instead of refining both with
    /// the extrinsics.
    #[arg(long)]
    hold_intrinsics: bool,
    /// Overwrite --out if it exists.
    #[arg(long)]
    force: bool,
}

fn parse_size(text: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| anyhow!("--image-size `{text}`: expected WxH, e.g. 640x480"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<u32>()
            .ok()
            .filter(|v| (16..=8192).contains(v))
            .ok_or_else(|| anyhow!("--image-size `{text}`: each side must be 16..=8192 px"))
    };
    Ok((parse(w)?, parse(h)?))
}

fn usage(e: impl Into<anyhow::Error>) -> Failure {
    Failure::Usage(e.into())
}

fn progress_line(p: &Progress<'_>) -> String {
    let side = |r: &Result<usize, String>| match r {
        Ok(n) => format!("{n} corners"),
        Err(e) => e.clone(),
    };
    format!(
        "calibrate: [{:>width$}/{}] {}: left {}, right {}",
        p.index,
        p.total,
        p.report.name,
        side(&p.report.left),
        side(&p.report.right),
        width = p.total.to_string().len()
    )
}

pub(crate) fn run(args: &Args) -> Result<(), Failure> {
    let board = Board::parse(&args.board, args.square_mm).map_err(usage)?;
    let mut options = CalibrateOptions::new(board);
    options.min_pairs = args.min_pairs;
    options.refine_intrinsics_in_stereo = !args.hold_intrinsics;
    if let Some(size) = &args.image_size {
        options.image_size_px = Some(parse_size(size).map_err(usage)?);
    }
    if let Some(path) = &args.mount_from {
        let rig =
            momac_types::config::load_rig(path).map_err(|e| usage(anyhow!("--mount-from: {e}")))?;
        options.arm_from_left = rig.arm_from_left;
    }
    if args.out.exists() && !args.force {
        return Err(usage(anyhow!(
            "{} exists: pass --force to overwrite it",
            args.out.display()
        )));
    }
    if !momac_calibrate::HAS_OPENCV {
        return Err(usage(CalibrateError::BuiltWithoutOpenCv));
    }

    let found: FoundPairs = match (&args.pairs, &args.left, &args.right) {
        (Some(dir), _, _) => momac_calibrate::pairs_in_dir(dir),
        (None, Some(l), Some(r)) => momac_calibrate::pairs_from_dirs(l, r),
        _ => unreachable!("clap requires --pairs or both --left and --right"),
    }
    .map_err(usage)?;
    for u in &found.unpaired {
        eprintln!("calibrate: skipping {u}");
    }
    eprintln!("calibrate: {} pair(s), board {board}", found.pairs.len());
    let calibration = momac_calibrate::calibrate(&found.pairs, &options, |p| {
        eprintln!("{}", progress_line(p));
    })
    .map_err(|e| match e {
        CalibrateError::TooFewPairs { .. }
        | CalibrateError::BuiltWithoutOpenCv
        | CalibrateError::Board(_)
        | CalibrateError::NoImages(_) => usage(e),
        other => Failure::Runtime(other.into()),
    })?;
    let mut calibration = calibration;
    calibration.rejected.extend(found.unpaired);
    calibration
        .write(&args.out)
        .context("writing the rig file")
        .map_err(Failure::Runtime)?;

    let rig = &calibration.rig;
    println!(
        "calibrated from {} pair(s): RMS left {:.4} px ({} views), right {:.4} px ({} views), stereo {:.4} px",
        calibration.stereo_pairs.len(),
        calibration.left_rms_px,
        calibration.left_views,
        calibration.right_rms_px,
        calibration.right_views,
        calibration.stereo_rms_px
    );
    for (name, cam) in [("left", rig.left), ("right", rig.right)] {
        println!(
            "  {name}: fc [{:.3}, {:.3}] px, cc [{:.3}, {:.3}] px, kc {:?}",
            cam.fx_px,
            cam.fy_px,
            cam.cx_px,
            cam.cy_px,
            cam.distortion.kc().map(|k| (k * 1e5).round() / 1e5)
        );
    }
    let (om, t) = momac_calibrate::convert::bouguet_extrinsics(&rig.right_from_left);
    println!(
        "  stereo: om [{:.5}, {:.5}, {:.5}] rad, T [{:.3}, {:.3}, {:.3}] mm, baseline {:.3} mm",
        om[0],
        om[1],
        om[2],
        t[0],
        t[1],
        t[2],
        rig.baseline_mm()
    );
    if !calibration.rejected.is_empty() {
        println!("not used ({}):", calibration.rejected.len());
        for r in &calibration.rejected {
            println!("  {r}");
        }
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_size("640x480").unwrap(), (640, 480));
        assert!(parse_size("640").is_err());
        assert!(parse_size("8x480").is_err());
    }
}
