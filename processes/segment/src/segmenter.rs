//! The stage: [`Segmenter`] for one camera, [`StereoSegmenter`] for a stereo frame.

use momac_types::config::{BlobSelection, SegmentConfig};
use momac_types::msg::{BlobPair, CameraBlob, Encoding, StereoFrameHeader};

use crate::components::{DEFAULT_RUN_CAPACITY, Labelled, Labeller, Near, Selection};
use crate::error::{CreateError, FrameError};
use crate::kernel::{self, Window};
use crate::moments::RawMoments;
use crate::roi::Roi;

/// Widest image accepted, px: the bound under which the integer moments cannot overflow and
/// stay exact as `f64` (see [the crate docs](crate#performance-and-exactness)).
pub const MAX_WIDTH_PX: u32 = 4096;

/// Tallest image accepted, px (same reason as [`MAX_WIDTH_PX`]).
pub const MAX_HEIGHT_PX: u32 = 4096;

/// Threshold + moments for the images of one camera (thesis §2.4, eq 3.46–3.47).
///
/// Built once for an image geometry; [`Segmenter::step`] then segments one mono8 image per
/// call in a single pass, without allocating. By default the moments are global — every bright
/// pixel of the image, the thesis's behaviour; [`Segmenter::set_roi`] restricts them to a
/// tracking window, [`Segmenter::set_selection`] to the largest connected bright region (so
/// that a reflection or another light does not pull the centroid off the LED).
#[derive(Debug, Clone, PartialEq)]
pub struct Segmenter {
    config: SegmentConfig,
    width_px: u32,
    height_px: u32,
    stride_bytes: u32,
    image_len: usize,
    roi: Option<Roi>,
    selection: Selection,
    /// The region table of [`Selection::Largest`], allocated when that selection is first set
    /// (a `Global` segmenter carries none).
    labeller: Option<Labeller>,
    /// Runs the table holds (or will hold, once allocated).
    run_capacity: usize,
    /// [`Selection::Tracking`]: where the blob was in the last frame, `None` until acquired
    /// and after it was lost.
    track: Option<Track>,
    /// [`Selection::Tracking`]: the window's reach beyond the blob, px.
    tracking_gate_px: u32,
    /// [`Selection::Tracking`]: frames in which the window around a tracked blob came up
    /// empty (the target moved too far, or left the view) and the whole image was searched.
    track_losses: u64,
}

/// The tracked blob of [`Selection::Tracking`]: centroid and extent, px.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    u_px: f64,
    v_px: f64,
    /// Half the side of the window: the blob's reach (twice its major semi-axis, which covers
    /// the bright pixels of a blob cut by the image edge too) plus the gate.
    half_px: u32,
}

impl Track {
    fn around(blob: &CameraBlob, gate_px: u32) -> Self {
        let reach = (2.0 * blob.major_axis_px).ceil().clamp(0.0, 4096.0) as u32;
        Self {
            u_px: blob.centroid_u_px,
            v_px: blob.centroid_v_px,
            half_px: reach.saturating_add(gate_px),
        }
    }
}

impl Segmenter {
    /// A segmenter for mono8 images of `width_px × height_px` pixels whose rows start
    /// `stride_bytes` apart (the bytes between a row's end and the next row are padding and
    /// are never read).
    ///
    /// # Errors
    ///
    /// [`CreateError`] when the image is empty, larger than [`MAX_WIDTH_PX`] ×
    /// [`MAX_HEIGHT_PX`], or the stride is shorter than a row. The configuration itself is
    /// valid by construction (loaded, or set through its checked setters).
    pub fn new(
        config: &SegmentConfig,
        width_px: u32,
        height_px: u32,
        stride_bytes: u32,
    ) -> Result<Self, CreateError> {
        if width_px == 0 || height_px == 0 {
            return Err(CreateError::EmptyImage {
                width_px,
                height_px,
            });
        }
        if width_px > MAX_WIDTH_PX {
            return Err(CreateError::TooWide { width_px });
        }
        if height_px > MAX_HEIGHT_PX {
            return Err(CreateError::TooTall { height_px });
        }
        if stride_bytes < width_px {
            return Err(CreateError::StrideTooShort {
                stride_bytes,
                width_px,
            });
        }
        let image_len = usize::try_from(stride_bytes)
            .ok()
            .and_then(|s| s.checked_mul(height_px as usize))
            .ok_or(CreateError::TooLarge {
                stride_bytes,
                height_px,
            })?;
        Ok(Self {
            config: *config,
            width_px,
            height_px,
            stride_bytes,
            image_len,
            roi: None,
            selection: Selection::Global,
            labeller: None,
            run_capacity: DEFAULT_RUN_CAPACITY.min(max_runs(width_px, height_px)),
            track: None,
            tracking_gate_px: config.tracking_gate_px(),
            track_losses: 0,
        })
    }

    /// Image width, px.
    pub fn width_px(&self) -> u32 {
        self.width_px
    }

    /// Image height, px.
    pub fn height_px(&self) -> u32 {
        self.height_px
    }

    /// Bytes from one row to the next.
    pub fn stride_bytes(&self) -> u32 {
        self.stride_bytes
    }

    /// Bytes of one image, `stride × height`: what [`Segmenter::step`] expects.
    pub fn image_len(&self) -> usize {
        self.image_len
    }

    /// The configuration.
    pub fn config(&self) -> &SegmentConfig {
        &self.config
    }

    /// Segments the next images with `config` (a change made while running): its threshold
    /// and area bounds, its selection and tracking gate. The tracked blob is kept unless the
    /// selection changes ([`Segmenter::set_selection`]); the image geometry, the window and the
    /// region table stay. The `segment` process and the offline replay check both retune
    /// here, so a recording tuned while running is re-segmented as it was live.
    pub fn retune(&mut self, config: &SegmentConfig) {
        self.config = *config;
        let selection = selection_of(config.selection());
        if selection != self.selection {
            self.set_selection(selection);
        }
        self.set_tracking_gate(config.tracking_gate_px());
    }

    /// Restricts the moments to a tracking window (clipped to the image), or with `None`
    /// returns to global moments over the whole image (the thesis's behaviour, the default).
    /// Returns the window as clipped: an empty one means the next frames are "not seen".
    pub fn set_roi(&mut self, roi: Option<Roi>) -> Option<Roi> {
        self.roi = roi.map(|r| r.clip(self.width_px, self.height_px));
        self.roi
    }

    /// The tracking window in force (clipped), `None` for global moments.
    pub fn roi(&self) -> Option<Roi> {
        self.roi
    }

    /// Chooses which bright pixels the moments are taken over: [`Selection::Global`] (the
    /// thesis, eq 3.46–3.47 over all of them; the default), [`Selection::Largest`] (the
    /// largest 8-connected region only), [`Selection::Tracking`] (the largest
    /// near the previous frame's blob) or [`Selection::Scored`] (the best LED candidate, near
    /// the previous frame's blob once acquired). The first switch to a labelling selection allocates the
    /// region table ([`Segmenter::run_capacity`] runs) — here, at configuration time, never in
    /// [`Segmenter::step`]. A window set with [`Segmenter::set_roi`] bounds all three.
    /// Forgets the tracked blob.
    pub fn set_selection(&mut self, selection: Selection) {
        self.selection = selection;
        self.track = None;
        if selection.labels_regions() && self.labeller.is_none() {
            self.labeller = Some(Labeller::new(self.run_capacity));
        }
    }

    /// [`Selection::Tracking`]: how far beyond the blob's extent the window around the previous
    /// frame's blob reaches, px (at least 1; `segment.tracking_gate_px` of the configuration
    /// unless set here). It bounds how far the target may move in the image between two frames
    /// — at 30 fps a turn at the platform's fastest yaw rate moves it ~12 px, at the thesis's
    /// 180 ms ~65 px — and how near a distractor may come before it can be taken for it.
    pub fn set_tracking_gate(&mut self, gate_px: u32) {
        self.tracking_gate_px = gate_px.max(1);
    }

    /// The tracking gate in force, px.
    pub fn tracking_gate_px(&self) -> u32 {
        self.tracking_gate_px
    }

    /// [`Selection::Tracking`]: the window the next frame is searched in first (inside the
    /// image and [`Segmenter::set_roi`]'s window), or `None` when nothing is tracked.
    pub fn tracking_window(&self) -> Option<Roi> {
        let bounds = self
            .roi
            .unwrap_or(Roi::new(0, 0, self.width_px, self.height_px));
        self.track
            .map(|t| Roi::centred(t.u_px, t.v_px, t.half_px, t.half_px).intersect(bounds))
    }

    /// [`Selection::Tracking`]: frames in which the tracked blob was not found in its window
    /// and the whole image (or [`Segmenter::set_roi`]'s window) was searched again.
    pub fn track_losses(&self) -> u64 {
        self.track_losses
    }

    /// The selection in force.
    pub fn selection(&self) -> Selection {
        self.selection
    }

    /// Sets how many runs (horizontal stretches of bright pixels in one row) the region table
    /// of [`Selection::Largest`] holds; default [`DEFAULT_RUN_CAPACITY`], and never more than
    /// the image can have (`⌈width/2⌉·height`). Reallocates the table if one is allocated and
    /// resets [`Segmenter::run_overflows`]. A frame with more runs gets the global moments.
    pub fn set_run_capacity(&mut self, runs: usize) {
        self.run_capacity = runs.min(max_runs(self.width_px, self.height_px));
        if self.labeller.is_some() {
            self.labeller = Some(Labeller::new(self.run_capacity));
        }
    }

    /// Runs the region table of [`Selection::Largest`] holds (see
    /// [`Segmenter::set_run_capacity`]).
    pub fn run_capacity(&self) -> usize {
        self.run_capacity
    }

    /// Frames segmented with [`Selection::Largest`] that had more bright runs than
    /// [`Segmenter::run_capacity`] and therefore got the **global** moments instead of the
    /// largest region's (counted, not an error: the table is fixed so that `step` never
    /// allocates). The process logs when this grows — such a frame is bright or noisy enough
    /// that the threshold is probably wrong. 0 while the selection has always been `Global`.
    pub fn run_overflows(&self) -> u64 {
        self.labeller.as_ref().map_or(0, Labeller::overflows)
    }

    /// Connected bright regions (8-connectivity) found in the last frame segmented with
    /// [`Selection::Largest`]: 1 means no distractor was in view. 0 if nothing was bright, the
    /// frame overflowed the run table, or the selection has always been `Global`.
    pub fn last_region_count(&self) -> u32 {
        self.labeller.as_ref().map_or(0, Labeller::last_regions)
    }

    /// Segments one image: raw moments of the pixels strictly brighter than the threshold
    /// (inside the window, if one is set; of the largest connected region only, with
    /// [`Selection::Largest`]), and the centroid, orientation and axes that follow.
    /// The blob is "not seen" (`seen = 0`, derived fields zero) with fewer than `min_area_px`
    /// such pixels. One pass, no allocation.
    ///
    /// # Errors
    ///
    /// [`FrameError::ImageLength`] if `image` is not [`Segmenter::image_len`] bytes.
    pub fn step(&mut self, image: &[u8]) -> Result<CameraBlob, FrameError> {
        if !self.selection.tracks() {
            return Ok(self
                .selected_moments(image)?
                .to_blob(self.config.min_area_px()));
        }
        let search = self.window_for(image)?;
        let min_area_px = self.config.min_area_px();
        let tracking = self.tracking_window();
        if let Some(window) = tracking {
            let near = self.near();
            let mut blob = self
                .region_in(image, window.window(), near)
                .to_blob(min_area_px);
            if blob.is_seen() {
                self.track = Some(Track::around(&blob, self.tracking_gate_px));
                blob.window_px = window.corners_px();
                return Ok(blob);
            }
            self.track_losses += 1;
        }
        let mut blob = self.region_in(image, search, None).to_blob(min_area_px);
        self.track = blob
            .is_seen()
            .then(|| Track::around(&blob, self.tracking_gate_px));
        blob.window_px = tracking.map_or([0; 4], |w| w.corners_px());
        Ok(blob)
    }

    /// Where the tracked blob was, for the scored selection's continuity weight.
    fn near(&self) -> Option<Near> {
        self.track.map(|t| Near {
            u_px: t.u_px,
            v_px: t.v_px,
            gate_px: f64::from(self.tracking_gate_px),
        })
    }

    /// The moments of the region the selection takes in `window`: the best-scored candidate
    /// (weighted by its distance from `near`, when tracking) for [`Selection::Scored`], the
    /// largest region otherwise.
    fn region_in(&mut self, image: &[u8], window: Window, near: Option<Near>) -> RawMoments {
        if self.selection != Selection::Scored {
            return self.largest_in(image, window);
        }
        let (stride, threshold) = (self.stride_bytes as usize, self.config.threshold());
        let areas = self.config.min_area_px()..=self.config.max_area_px();
        match self.labeller.as_mut() {
            Some(labeller) => {
                match labeller.label_scored(image, stride, window, threshold, areas, near) {
                    Labelled::Largest(m) | Labelled::Overflow(m) => m,
                }
            }
            None => kernel::accumulate(image, stride, window, threshold),
        }
    }

    /// The largest region's moments in `window` (the global ones if the run table overflows).
    fn largest_in(&mut self, image: &[u8], window: Window) -> RawMoments {
        let (stride, threshold) = (self.stride_bytes as usize, self.config.threshold());
        match self.labeller.as_mut() {
            Some(labeller) => match labeller.label(image, stride, window, threshold) {
                Labelled::Largest(m) | Labelled::Overflow(m) => m,
            },
            None => kernel::accumulate(image, stride, window, threshold),
        }
    }

    /// The raw moments [`Segmenter::step`] starts from, under the selection in force (same
    /// checks, same pass). `&mut self`: [`Selection::Largest`] works in the segmenter's region
    /// table. For [`Selection::Tracking`] these are the largest region's in the tracking
    /// window (or the search window when nothing is tracked), and the track is not updated.
    ///
    /// # Errors
    ///
    /// [`FrameError::ImageLength`] if `image` is not [`Segmenter::image_len`] bytes.
    pub fn selected_moments(&mut self, image: &[u8]) -> Result<RawMoments, FrameError> {
        let mut window = self.window_for(image)?;
        Ok(match self.selection {
            Selection::Global => kernel::accumulate(
                image,
                self.stride_bytes as usize,
                window,
                self.config.threshold(),
            ),
            Selection::Largest => self.largest_in(image, window),
            Selection::Tracking | Selection::Scored => {
                if let Some(w) = self.tracking_window() {
                    window = w.window();
                }
                let near = self.near();
                self.region_in(image, window, near)
            }
        })
    }

    /// The **global** raw moments — every bright pixel of the image or tracking window, the
    /// thesis's eq 3.46–3.47 input — whatever the selection (with [`Selection::Global`] this
    /// is what [`Segmenter::step`] starts from). Same checks and pass as `step`.
    ///
    /// # Errors
    ///
    /// [`FrameError::ImageLength`] if `image` is not [`Segmenter::image_len`] bytes.
    pub fn moments(&self, image: &[u8]) -> Result<RawMoments, FrameError> {
        let window = self.window_for(image)?;
        Ok(kernel::accumulate(
            image,
            self.stride_bytes as usize,
            window,
            self.config.threshold(),
        ))
    }

    /// Checks the buffer length; the pixels to look at (the tracking window or the image).
    /// The [`Selection::Scored`] candidates of `image`'s search window that [`led_score`]
    /// rates highest (continuity not weighed), best first, at most `out`'s capacity, as
    /// blobs; none with another selection. `scratch` is working space of the same capacity.
    ///
    /// [`led_score`]: crate::led_score
    fn candidates(
        &mut self,
        image: &[u8],
        scratch: &mut Vec<(f64, RawMoments)>,
        out: &mut Vec<CameraBlob>,
    ) -> Result<(), FrameError> {
        out.clear();
        let window = self.window_for(image)?;
        let (stride, threshold) = (self.stride_bytes as usize, self.config.threshold());
        let (min_area_px, areas) = (
            self.config.min_area_px(),
            self.config.min_area_px()..=self.config.max_area_px(),
        );
        if self.selection != Selection::Scored {
            return Ok(());
        }
        if let Some(labeller) = self.labeller.as_mut() {
            labeller.top_scored(image, stride, window, threshold, areas, scratch);
            out.extend(scratch.iter().map(|(_, m)| m.to_blob(min_area_px)));
        }
        Ok(())
    }

    /// Tracks `blob` from now on (a stereo check chose it over the one the selection took).
    fn track_blob(&mut self, blob: &CameraBlob) {
        if self.selection.tracks() {
            self.track = Some(Track::around(blob, self.tracking_gate_px));
        }
    }

    fn window_for(&self, image: &[u8]) -> Result<Window, FrameError> {
        if image.len() != self.image_len {
            return Err(FrameError::ImageLength {
                actual: image.len(),
                expected: self.image_len,
                stride_bytes: self.stride_bytes,
                height_px: self.height_px,
            });
        }
        Ok(match self.roi {
            None => Window::full(self.width_px as usize, self.height_px as usize),
            Some(roi) => roi.window(),
        })
    }
}

/// The selection a configuration names.
fn selection_of(selection: BlobSelection) -> Selection {
    match selection {
        BlobSelection::Global => Selection::Global,
        BlobSelection::Largest => Selection::Largest,
        BlobSelection::Tracking => Selection::Tracking,
        BlobSelection::Scored => Selection::Scored,
    }
}

/// Most runs a `width × height` image can have: every other pixel of every row bright.
fn max_runs(width_px: u32, height_px: u32) -> usize {
    (width_px as usize).div_ceil(2) * height_px as usize
}

/// Both cameras of a stereo frame: one [`Segmenter`] each, so that each can have its own
/// tracking window.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoSegmenter {
    left: Segmenter,
    right: Segmenter,
    /// Working space of [`StereoSegmenter::step_checked`].
    scratch: PairScratch,
    /// Frames in which [`StereoSegmenter::step_checked`] replaced an implausible pair.
    pairs_replaced: u64,
}

/// How many candidates per camera [`StereoSegmenter::step_checked`] pairs up: the LED and a
/// few lights that outshine it (16 pairs checked at most).
pub const STEREO_CANDIDATES: usize = 4;

/// Buffers of [`StereoSegmenter::step_checked`], allocated once; never part of equality.
#[derive(Clone)]
struct PairScratch {
    scored: Vec<(f64, RawMoments)>,
    left: Vec<CameraBlob>,
    right: Vec<CameraBlob>,
}

impl PairScratch {
    fn new() -> Self {
        Self {
            scored: Vec::with_capacity(STEREO_CANDIDATES),
            left: Vec::with_capacity(STEREO_CANDIDATES),
            right: Vec::with_capacity(STEREO_CANDIDATES),
        }
    }
}

impl PartialEq for PairScratch {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for PairScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PairScratch")
    }
}

impl StereoSegmenter {
    /// Segmenters for two images of the same geometry (see [`Segmenter::new`]).
    ///
    /// # Errors
    ///
    /// As [`Segmenter::new`].
    pub fn new(
        config: &SegmentConfig,
        width_px: u32,
        height_px: u32,
        stride_bytes: u32,
    ) -> Result<Self, CreateError> {
        let left = Segmenter::new(config, width_px, height_px, stride_bytes)?;
        Ok(Self {
            right: left.clone(),
            left,
            scratch: PairScratch::new(),
            pairs_replaced: 0,
        })
    }

    /// Segmenters for the geometry a frame header announces.
    ///
    /// # Errors
    ///
    /// [`CreateError::UnsupportedEncoding`] unless the header says mono8; otherwise as
    /// [`Segmenter::new`].
    pub fn for_header(
        config: &SegmentConfig,
        header: &StereoFrameHeader,
    ) -> Result<Self, CreateError> {
        if header.encoding() != Some(Encoding::Mono8) {
            return Err(CreateError::UnsupportedEncoding {
                code: header.encoding,
                mono8: Encoding::Mono8.code(),
            });
        }
        Self::new(
            config,
            header.width_px,
            header.height_px,
            header.stride_bytes,
        )
    }

    /// Segmenters for `header`'s geometry set up as `config` says: its blob selection
    /// (`global`, `largest`, `tracking`) and tracking gate. The `segment` process and the
    /// offline replay check both build theirs here, so a replayed recording is segmented
    /// exactly as it was live.
    ///
    /// # Errors
    ///
    /// As [`StereoSegmenter::for_header`].
    pub fn configured(
        config: &SegmentConfig,
        header: &StereoFrameHeader,
    ) -> Result<Self, CreateError> {
        let mut s = Self::for_header(config, header)?;
        s.set_selection(selection_of(config.selection()));
        s.left_mut().set_tracking_gate(config.tracking_gate_px());
        s.right_mut().set_tracking_gate(config.tracking_gate_px());
        Ok(s)
    }

    /// [`Segmenter::retune`] of both cameras: the next frame is segmented with `config`.
    pub fn retune(&mut self, config: &SegmentConfig) {
        self.left.retune(config);
        self.right.retune(config);
    }

    /// Sets the selection of both cameras (see [`Segmenter::set_selection`]).
    pub fn set_selection(&mut self, selection: Selection) {
        self.left.set_selection(selection);
        self.right.set_selection(selection);
    }

    /// [`Segmenter::track_losses`] of both cameras together.
    pub fn track_losses(&self) -> u64 {
        self.left.track_losses() + self.right.track_losses()
    }

    /// The selection in force (both cameras always share it through
    /// [`StereoSegmenter::set_selection`]; this is the left one's).
    pub fn selection(&self) -> Selection {
        self.left.selection()
    }

    /// [`Segmenter::run_overflows`] of both cameras together: frames × cameras that fell back
    /// to global moments.
    pub fn run_overflows(&self) -> u64 {
        self.left.run_overflows() + self.right.run_overflows()
    }

    /// Frames in which [`StereoSegmenter::step_checked`] found the selected pair implausible
    /// and took another.
    pub fn pairs_replaced(&self) -> u64 {
        self.pairs_replaced
    }

    /// The left camera's segmenter.
    pub fn left(&self) -> &Segmenter {
        &self.left
    }

    /// The left camera's segmenter, e.g. to set its tracking window.
    pub fn left_mut(&mut self) -> &mut Segmenter {
        &mut self.left
    }

    /// The right camera's segmenter.
    pub fn right(&self) -> &Segmenter {
        &self.right
    }

    /// The right camera's segmenter, e.g. to set its tracking window.
    pub fn right_mut(&mut self) -> &mut Segmenter {
        &mut self.right
    }

    /// Segments both images of a frame (payload = left image then right image, as
    /// `stereo/frames` carries them). The pair's trace and `left_right_skew_ns` are the
    /// header's, unchanged: the caller stamps `Stage::Segment` when it publishes.
    ///
    /// # Errors
    ///
    /// [`FrameError::Encoding`] unless the header says mono8, [`FrameError::Geometry`] if its
    /// size or stride is not the configured one, [`FrameError::PayloadLength`] if the payload is
    /// not the two images the header announces.
    pub fn step(
        &mut self,
        header: &StereoFrameHeader,
        payload: &[u8],
    ) -> Result<BlobPair, FrameError> {
        let (left, right) = self.images(header, payload)?;
        Ok(BlobPair {
            trace: header.trace,
            left: self.left.step(left)?,
            right: self.right.step(right)?,
            left_right_skew_ns: header.left_right_skew_ns,
        })
    }

    /// [`StereoSegmenter::step`], and with [`Selection::Scored`] a stereo check: when both
    /// cameras see a blob but `plausible(left, right)` says the two cannot be one target (the
    /// rig's geometry: off the epipolar line, beyond range, above the ceiling — a lamp seen
    /// by both, or a lamp in one and the LED in the other), the [`STEREO_CANDIDATES`] best
    /// candidates of each image are paired up and the plausible pair with the highest score
    /// product is taken (and tracked from then on). Without one, the selected pair stands and
    /// triangulation flags it. One camera's selection alone cannot tell a lamp 5 m away from
    /// the LED at 1 m; the pair can.
    ///
    /// # Errors
    ///
    /// As [`StereoSegmenter::step`].
    pub fn step_checked(
        &mut self,
        header: &StereoFrameHeader,
        payload: &[u8],
        mut plausible: impl FnMut(&CameraBlob, &CameraBlob) -> bool,
    ) -> Result<BlobPair, FrameError> {
        let mut pair = self.step(header, payload)?;
        if self.selection() != Selection::Scored
            || !pair.left.is_seen()
            || !pair.right.is_seen()
            || plausible(&pair.left, &pair.right)
        {
            return Ok(pair);
        }
        let (left, right) = self.images(header, payload)?;
        let s = &mut self.scratch;
        self.left.candidates(left, &mut s.scored, &mut s.left)?;
        self.right.candidates(right, &mut s.scored, &mut s.right)?;
        // Candidates come best first: the first plausible pair in order of rank sum is
        // (nearly) the best product; ties go to the left's better candidate.
        let mut best = None;
        'ranks: for rank in 0..(s.left.len() + s.right.len()) {
            for i in 0..=rank.min(s.left.len().saturating_sub(1)) {
                let j = rank - i;
                let (Some(l), Some(r)) = (s.left.get(i), s.right.get(j)) else {
                    continue;
                };
                if plausible(l, r) {
                    best = Some((*l, *r));
                    break 'ranks;
                }
            }
        }
        if let Some((mut l, mut r)) = best {
            self.left.track_blob(&l);
            self.right.track_blob(&r);
            (l.window_px, r.window_px) = (pair.left.window_px, pair.right.window_px);
            (pair.left, pair.right) = (l, r);
            self.pairs_replaced += 1;
        }
        Ok(pair)
    }

    /// The two images of a frame, once its header is checked against the configuration.
    fn images<'a>(
        &self,
        header: &StereoFrameHeader,
        payload: &'a [u8],
    ) -> Result<(&'a [u8], &'a [u8]), FrameError> {
        if header.encoding() != Some(Encoding::Mono8) {
            return Err(FrameError::Encoding {
                code: header.encoding,
                mono8: Encoding::Mono8.code(),
            });
        }
        let geometry = (header.width_px, header.height_px, header.stride_bytes);
        let expected = (
            self.left.width_px,
            self.left.height_px,
            self.left.stride_bytes,
        );
        if geometry != expected {
            return Err(FrameError::Geometry {
                width_px: header.width_px,
                height_px: header.height_px,
                stride_bytes: header.stride_bytes,
                expected_width_px: expected.0,
                expected_height_px: expected.1,
                expected_stride_bytes: expected.2,
            });
        }
        header.split(payload).ok_or(FrameError::PayloadLength {
            actual: payload.len(),
            expected: header.payload_len(),
        })
    }
}
