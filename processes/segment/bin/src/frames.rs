//! What `segment` does with one frame, without the ports: the segmenter for the frame's shape
//! (rebuilt when a capture restarts with another camera size), the step, and the log lines
//! that explain a lost track or an overflowing region table.

use momac_segment::{Roi, StereoSegmenter};
use momac_triangulate::Triangulate;
use momac_types::config::SegmentConfig;
use momac_types::msg::{BlobPair, CameraBlob, StereoFrameHeader};
use tracing::{info, warn};

/// segment's state between frames.
pub struct Frames {
    cfg: SegmentConfig,
    /// The segmenter for the current frame shape (`None` before the first frame).
    segmenter: Option<StereoSegmenter>,
    /// The stereo check: whether a pair can be one target (triangulate's rig and bounds).
    check: Triangulate,
    /// The newest frame handed to [`Frames::segment`].
    last_seq: Option<u64>,
}

impl Frames {
    /// No segmenter yet: it is built for the first frame's shape. `check` judges pairs.
    pub fn new(cfg: SegmentConfig, check: Triangulate) -> Self {
        Self {
            cfg,
            segmenter: None,
            check,
            last_seq: None,
        }
    }

    /// The first frame not segmented yet: a change applied now applies from it on (0 before
    /// the first frame).
    pub fn next_frame_seq(&self) -> u64 {
        self.last_seq.map_or(0, |s| s.saturating_add(1))
    }

    /// Segments the next frames with `cfg` (a change made while running;
    /// [`momac_segment::StereoSegmenter::retune`]).
    pub fn retune(&mut self, cfg: &SegmentConfig) {
        self.cfg = *cfg;
        if let Some(s) = self.segmenter.as_mut() {
            s.retune(cfg);
        }
    }

    /// The blob pair of the frame `header` describes, `payload` its two images. `None` when
    /// the frame is skipped (logged): a shape no segmenter can be built for, or a payload the
    /// step refuses; the caller counts it as an error.
    pub fn segment(&mut self, header: &StereoFrameHeader, payload: &[u8]) -> Option<BlobPair> {
        self.last_seq = Some(header.sequence());
        if !self.segmenter.as_ref().is_some_and(|s| fits(s, header)) {
            match segmenter_for(&self.cfg, header) {
                Ok(s) => self.segmenter = Some(s),
                Err(e) => {
                    warn!("segment: frame {}: {e}; skipped", header.sequence());
                    return None;
                }
            }
        }
        let s = self.segmenter.as_mut()?;
        let overflows = s.run_overflows();
        let (losses, windows) = (s.track_losses(), tracking_windows(s));
        let replaced = s.pairs_replaced();
        let check = &self.check;
        let result = s.step_checked(header, payload, |l, r| check.pair_is_plausible(l, r));
        if s.pairs_replaced() > replaced && replaced == 0 {
            info!(
                "segment: frame {}: the selected pair cannot be one target (rig geometry); took the best plausible pair of the leading candidates (counted; logged once)",
                header.sequence()
            );
        }
        if s.track_losses() > losses {
            let brightest = payload.iter().copied().max().unwrap_or(0);
            info!(
                "segment: frame {}: the tracked blob left its window (left {:?}, right {:?}); searched the whole image: {:?}, brightest pixel {} (losses so far {})",
                header.sequence(),
                windows.0,
                windows.1,
                result.as_ref().map(|p| [centre(&p.left), centre(&p.right)]),
                brightest,
                s.track_losses()
            );
        }
        if s.run_overflows() > overflows && overflows == 0 {
            warn!(
                "segment: frame {} has more bright runs than the region table holds: its moments are global (counted; logged once)",
                header.sequence()
            );
        }
        match result {
            Ok(pair) => Some(pair),
            Err(e) => {
                warn!("segment: frame {}: {e}; skipped", header.sequence());
                None
            }
        }
    }
}

/// The segmenter for frames shaped like `header`; rebuilt when the shape changes (a capture
/// restarted with another camera size), which is logged.
fn segmenter_for(
    cfg: &SegmentConfig,
    header: &StereoFrameHeader,
) -> Result<StereoSegmenter, momac_segment::CreateError> {
    let s = StereoSegmenter::configured(cfg, header)?;
    info!(
        "segment: frames {}x{} (stride {}), threshold {}, min area {} px, selection {} (tracking gate {} px)",
        header.width_px,
        header.height_px,
        header.stride_bytes,
        cfg.threshold(),
        cfg.min_area_px(),
        s.selection(),
        cfg.tracking_gate_px(),
    );
    Ok(s)
}

/// Both cameras' tracking windows, for the log.
fn tracking_windows(s: &StereoSegmenter) -> (Option<Roi>, Option<Roi>) {
    (s.left().tracking_window(), s.right().tracking_window())
}

/// A blob's centroid and area for the log (`None` when not seen).
fn centre(blob: &CameraBlob) -> Option<(i64, i64, u64)> {
    blob.is_seen().then(|| {
        (
            blob.centroid_u_px.round() as i64,
            blob.centroid_v_px.round() as i64,
            blob.m00 as u64,
        )
    })
}

/// Whether `s` was built for frames of `header`'s size.
fn fits(s: &StereoSegmenter, header: &StereoFrameHeader) -> bool {
    let l = s.left();
    (l.width_px(), l.height_px(), l.stride_bytes())
        == (header.width_px, header.height_px, header.stride_bytes)
}
