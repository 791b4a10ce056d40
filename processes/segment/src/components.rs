//! Selecting the LED among other bright spots: the moments of the largest connected bright
//! region instead of all bright pixels (SPEC §4).
//!
//! # Why
//!
//! The thesis computes *global* moments (eq 3.46–3.47 over every pixel above the threshold,
//! §2.4). With a single LED in view that is the LED; with a distractor in view — a reflection,
//! a lamp, the other robot's LED — the centroid lands somewhere between the spots, on no object
//! at all, and triangulation turns it into a point in mid-air. [`Selection::Largest`] keeps the
//! pixels of one 8-connected region only, the one with the most pixels, on the assumption that
//! the LED is the largest bright thing in view (a tracking window, [`crate::Roi`], handles the
//! case where it is not). [`Selection::Global`] stays the default: the thesis's behaviour.
//!
//! # How
//!
//! One pass over the image (or the tracking window), built like the fused kernel
//! ([`crate::kernel`]) so that dark pixels cost next to nothing:
//!
//! 1. **Skips.** Bands of [`BAND`] rows, then rows, then 64-byte chunks whose maximum is not
//!    above the threshold are skipped after one vectorised max reduction — on an LED frame that
//!    is nearly the whole image.
//! 2. **Runs.** In a bright chunk a 64-bit mask of the bright pixels is formed; its transitions
//!    `mask ^ (mask << 1 | carry)` are the starts and ends of the horizontal *runs* of bright
//!    pixels, read off with `trailing_zeros`. A run is `(row, first column, one past the last)`.
//! 3. **Union-find over runs.** A run is connected to each run of the row above that overlaps
//!    it or touches it diagonally (8-connectivity: `[s, e)` and `[s', e')` are connected when
//!    `s ≤ e'` and `s' ≤ e`); a two-pointer walk over the two rows' runs finds them and unites
//!    their sets. The smaller index always becomes the root, so a region's root is its first
//!    run in scan order — which makes the tie-break ("the first region in scan order") free, and
//!    lets one sweep in index order flatten every run onto its root. Regions that meet only
//!    further down (a U, a comb) are merged when the joining run is found.
//! 4. **Moments.** Each run's count, `Σu`, `Σu²` come in closed form from its ends; a region's
//!    moments fold them with the row index exactly as the kernel folds a row's sums —
//!    `m00 += c`, `m10 += Σu`, `m01 += v·c`, `m20 += Σu²`, `m11 += v·Σu`, `m02 += v²·c`, all
//!    integers. Integer addition does not care about grouping, so with a single bright region
//!    the result is *exactly* the global moments, bit for bit.
//!
//! # Fixed capacity
//!
//! The run table, parents and per-region counts are allocated once, when the selection is set
//! ([`Labeller::new`], [`DEFAULT_RUN_CAPACITY`] runs), never per frame. A frame with more runs
//! than that (a bright, noisy or textured scene: 8192 runs is ~85 px of run per row at 640×480)
//! is not an LED frame the selection can help with; rather than allocate, the frame gets the
//! global moments and the overflow is counted ([`crate::Segmenter::run_overflows`]) for the
//! process to log.

use std::fmt;
use std::str::FromStr;

use crate::kernel::{self, BAND, CHUNK, Window, band_max, max_of};
use crate::moments::RawMoments;

/// Runs the region table holds unless told otherwise: 8192 runs × 20 bytes = 160 KiB per
/// camera. An LED frame has a few dozen (one per row of each spot).
pub const DEFAULT_RUN_CAPACITY: usize = 8192;

/// Which bright pixels the moments are taken over (SPEC §4: the thesis's global moments, or
/// something smarter that keeps them available).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Selection {
    /// Every pixel brighter than the threshold (inside the tracking window, if any): the
    /// thesis's global moments, eq 3.46–3.47. Distractors in view pull the centroid off the LED.
    #[default]
    Global,
    /// Only the largest 8-connected region of bright pixels (the most pixels; on a tie, the
    /// region reached first in raster order). Distractors smaller than the LED are ignored.
    Largest,
    /// The largest region to acquire the target, then the largest region inside a window
    /// around where it was in the previous frame ([`crate::Segmenter::set_tracking_gate`]);
    /// the whole image again when the window comes up empty. A distractor that images larger
    /// than the LED later in the approach (a nearer lamp) is then ignored as long as it stays
    /// outside the window.
    Tracking,
    /// As [`Selection::Tracking`], but the region taken — to acquire and inside the window — is
    /// the best LED candidate rather than the largest: among the regions of
    /// `min_area_px..=max_area_px` pixels, the one with the highest [`led_score`] (a saturated
    /// core, a round and filled shape, size). A window-sized bright region, a bright
    /// illumination gradient and the noise speckle along its edge are not candidates at all.
    Scored,
}

impl Selection {
    /// The name used in configuration files: `"global"`, `"largest"`, `"tracking"` or
    /// `"scored"`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Global => "global",
            Self::Largest => "largest",
            Self::Tracking => "tracking",
            Self::Scored => "scored",
        }
    }

    /// Whether this selection follows the blob from frame to frame in a window.
    pub const fn tracks(self) -> bool {
        matches!(self, Self::Tracking | Self::Scored)
    }

    /// Whether this selection labels connected regions (needs the region table).
    pub const fn labels_regions(self) -> bool {
        !matches!(self, Self::Global)
    }
}

impl fmt::Display for Selection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A selection name that is not `"global"`, `"largest"`, `"tracking"` or `"scored"`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "segment.selection = {value:?} is not one of \"global\" (thesis), \"largest\", \"tracking\" or \"scored\""
)]
pub struct ParseSelectionError {
    /// The text given.
    pub value: String,
}

impl FromStr for Selection {
    type Err = ParseSelectionError;

    /// `"global"`, `"largest"`, `"tracking"` or `"scored"`, exactly (lower case), as in
    /// `controller.toml`'s `[segment]`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "global" => Ok(Self::Global),
            "largest" => Ok(Self::Largest),
            "tracking" => Ok(Self::Tracking),
            "scored" => Ok(Self::Scored),
            _ => Err(ParseSelectionError {
                value: s.to_owned(),
            }),
        }
    }
}

/// A horizontal run of bright pixels: row `v`, columns `s..e` (absolute, half open).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Run {
    v: u32,
    s: u32,
    e: u32,
}

impl Run {
    /// The run's contribution to the raw moments, folded as the kernel folds a row.
    #[inline]
    fn moments(self) -> RawMoments {
        let (v, s, e) = (u64::from(self.v), u64::from(self.s), u64::from(self.e));
        let c = e - s;
        // Σ_{u=s}^{e-1} u: c terms from s to e − 1 (the product is even).
        let su = (s + e - 1) * c / 2;
        let suu = sum_of_squares_below(e) - sum_of_squares_below(s);
        RawMoments {
            m00: c,
            m10: su,
            m01: v * c,
            m20: suu,
            m11: v * su,
            m02: v * v * c,
        }
    }
}

/// `Σ_{u<n} u² = n(n − 1)(2n − 1)/6` (0 for n = 0).
#[inline]
fn sum_of_squares_below(n: u64) -> u64 {
    n * n.saturating_sub(1) * (2 * n).saturating_sub(1) / 6
}

/// What one labelling pass produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Labelled {
    /// The moments of the largest region (all zero if nothing is bright).
    Largest(RawMoments),
    /// More runs than the table holds: the global moments instead.
    Overflow(RawMoments),
}

/// What [`Labeller::scan_window`] left in the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scanned {
    /// The window is empty: nothing scanned.
    Empty,
    /// More runs than the table holds: nothing usable in it.
    Overflow,
    /// The window's runs, united into regions.
    Regions,
}

/// The region table of [`Selection::Largest`]: preallocated buffers and the overflow counter.
///
/// Cloning copies the buffers at their full length (boxed slices, not `Vec`s whose clone
/// would shrink to the used length), so a clone has the same capacity. Equality compares the
/// capacity and the counters, not the scratch contents.
#[derive(Clone)]
pub(crate) struct Labeller {
    runs: Box<[Run]>,
    /// `parent[i] ≤ i`; a root has `parent[i] = i`. After [`Labeller::label`] every run points
    /// at its root directly.
    parent: Box<[u32]>,
    /// Pixel count of the region rooted at `i` (meaningful for roots only).
    count: Box<[u32]>,
    /// [`Labeller::label_scored`]: what the candidate region rooted at `i` holds (meaningful
    /// for candidate roots only).
    stats: Box<[Candidate]>,
    /// Runs in use this frame.
    len: usize,
    /// Frames that overflowed the table since construction.
    overflows: u64,
    /// Regions found in the last frame (0 after an overflow).
    last_regions: u32,
}

impl Labeller {
    /// A table of `capacity` runs (allocated here, once).
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            runs: vec![Run::default(); capacity].into_boxed_slice(),
            parent: vec![0; capacity].into_boxed_slice(),
            count: vec![0; capacity].into_boxed_slice(),
            stats: vec![Candidate::default(); capacity].into_boxed_slice(),
            len: 0,
            overflows: 0,
            last_regions: 0,
        }
    }

    /// Runs the table holds.
    pub(crate) fn capacity(&self) -> usize {
        self.runs.len()
    }

    /// Frames since construction with more runs than [`Labeller::capacity`].
    pub(crate) fn overflows(&self) -> u64 {
        self.overflows
    }

    /// Connected bright regions in the last frame labelled (0 if it overflowed).
    pub(crate) fn last_regions(&self) -> u32 {
        self.last_regions
    }

    /// The moments of the largest 8-connected region of pixels of `window` strictly brighter
    /// than `threshold`, or the global moments if the frame has more runs than the table holds.
    /// Same contract on `image`, `stride` and `window` as [`kernel::accumulate`].
    pub(crate) fn label(
        &mut self,
        image: &[u8],
        stride: usize,
        window: Window,
        threshold: u8,
    ) -> Labelled {
        match self.scan_window(image, stride, window, threshold) {
            Scanned::Empty => Labelled::Largest(RawMoments::default()),
            Scanned::Overflow => {
                Labelled::Overflow(kernel::accumulate(image, stride, window, threshold))
            }
            Scanned::Regions => Labelled::Largest(self.largest()),
        }
    }

    /// Labels `window` afresh: the runs found and united, or why there are none to look at
    /// (an empty window; a table overflow, counted).
    fn scan_window(
        &mut self,
        image: &[u8],
        stride: usize,
        window: Window,
        threshold: u8,
    ) -> Scanned {
        self.len = 0;
        self.last_regions = 0;
        if window.is_empty() {
            return Scanned::Empty;
        }
        if self.scan(image, stride, window, threshold).is_err() {
            self.overflows += 1;
            self.len = 0;
            return Scanned::Overflow;
        }
        Scanned::Regions
    }

    /// Finds the runs and unites the connected ones. `Err` when the table is full.
    fn scan(
        &mut self,
        image: &[u8],
        stride: usize,
        window: Window,
        threshold: u8,
    ) -> Result<(), Full> {
        let row_len = window.u1 - window.u0;
        let row = |v: usize| {
            let start = v * stride + window.u0;
            &image[start..start + row_len]
        };
        // Indices of the runs of the row above, empty when that row had none.
        let mut above = 0..0;
        let mut band_start = window.v0;
        while band_start < window.v1 {
            let band_end = (band_start + BAND).min(window.v1);
            let band = band_start..band_end;
            band_start = band_end;
            if band_max(band.clone().map(row)) <= threshold {
                above = 0..0;
                continue;
            }
            for v in band {
                let px = row(v);
                if max_of(px) <= threshold {
                    above = 0..0;
                    continue;
                }
                let first = self.len;
                self.row_runs(px, window.u0 as u32, v as u32, threshold)?;
                let here = first..self.len;
                self.connect(above, here.clone());
                above = here;
            }
        }
        Ok(())
    }

    /// Appends the runs of one row (`px` starts at absolute column `u0`).
    #[inline]
    fn row_runs(&mut self, px: &[u8], u0: u32, v: u32, threshold: u8) -> Result<(), Full> {
        let (chunks, tail) = px.as_chunks::<CHUNK>();
        // Start column of the run still open at the end of the previous chunk.
        let mut open: Option<u32> = None;
        let mut base = u0;
        for chunk in chunks {
            // A dark chunk holds no run start, and no run end unless one is open.
            if open.is_some() || max_of(chunk) > threshold {
                self.transitions(bright_bits(chunk, threshold), base, v, &mut open)?;
            }
            base += CHUNK as u32;
        }
        if !tail.is_empty() {
            self.transitions(bright_bits(tail, threshold), base, v, &mut open)?;
            base += tail.len() as u32;
        }
        if let Some(s) = open {
            self.push(Run { v, s, e: base })?;
        }
        Ok(())
    }

    /// Opens and closes runs at the transitions of one chunk's mask (bit `k` = pixel
    /// `base + k` is bright); `open` carries a run across chunk boundaries.
    #[inline(always)]
    fn transitions(
        &mut self,
        bits: u64,
        base: u32,
        v: u32,
        open: &mut Option<u32>,
    ) -> Result<(), Full> {
        let carry = u64::from(open.is_some());
        let mut t = bits ^ ((bits << 1) | carry);
        while t != 0 {
            let u = base + t.trailing_zeros();
            match open.take() {
                None => *open = Some(u),
                Some(s) => self.push(Run { v, s, e: u })?,
            }
            t &= t - 1;
        }
        Ok(())
    }

    /// A new run, its own region for now.
    #[inline(always)]
    fn push(&mut self, run: Run) -> Result<(), Full> {
        let i = self.len;
        if i == self.runs.len() {
            return Err(Full);
        }
        self.runs[i] = run;
        self.parent[i] = i as u32;
        self.len = i + 1;
        Ok(())
    }

    /// Unites every run of `here` with each run of `above` (the row before) it touches,
    /// 8-connectivity. Both are sorted by column and disjoint, so a two-pointer walk sees each
    /// touching pair once; the run that ends first cannot touch anything further right.
    fn connect(&mut self, above: std::ops::Range<usize>, here: std::ops::Range<usize>) {
        let (mut i, mut j) = (above.start, here.start);
        while i < above.end && j < here.end {
            let (a, b) = (self.runs[i], self.runs[j]);
            if a.e < b.s {
                i += 1;
            } else if b.e < a.s {
                j += 1;
            } else {
                self.unite(i, j);
                if a.e < b.e {
                    i += 1;
                } else {
                    j += 1;
                }
            }
        }
    }

    /// The root of run `i`, halving the path on the way.
    #[inline]
    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] as usize != i {
            let grandparent = self.parent[self.parent[i] as usize];
            self.parent[i] = grandparent;
            i = grandparent as usize;
        }
        i
    }

    /// Merges two regions; the smaller root (the region's first run in scan order) stays root.
    #[inline]
    fn unite(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra < rb {
            self.parent[rb] = ra as u32;
        } else if rb < ra {
            self.parent[ra] = rb as u32;
        }
    }

    /// The moments of the 8-connected region of pixels of `window` strictly brighter than
    /// `threshold` that [`led_score`] (times [`Near::weight`], when tracking) rates highest
    /// among those of `areas` pixels (the first in scan order on a tie); all zero when no region qualifies, **and** when the frame has
    /// more runs than the table holds (a frame that bright or noisy gives no trustworthy
    /// candidate; the global moments would be a centroid on no object). Same contract on
    /// `image`, `stride` and `window` as [`kernel::accumulate`].
    pub(crate) fn label_scored(
        &mut self,
        image: &[u8],
        stride: usize,
        window: Window,
        threshold: u8,
        areas: std::ops::RangeInclusive<u32>,
        near: Option<Near>,
    ) -> Labelled {
        match self.scan_window(image, stride, window, threshold) {
            Scanned::Empty => return Labelled::Largest(RawMoments::default()),
            Scanned::Overflow => return Labelled::Overflow(RawMoments::default()),
            Scanned::Regions => self.gather(image, stride, &areas),
        }
        let n = self.len;
        let (mut best, mut best_score) = (None, f64::NEG_INFINITY);
        for i in 0..n {
            if self.parent[i] as usize == i && areas.contains(&self.count[i]) {
                let c = &self.stats[i];
                let mut score = led_score(c, threshold);
                if let (Some(near), Some(shape)) = (near, c.moments.shape()) {
                    score *= near.weight(shape.centroid_u_px, shape.centroid_v_px);
                }
                if score > best_score {
                    (best, best_score) = (Some(i), score);
                }
            }
        }
        Labelled::Largest(best.map_or_else(RawMoments::default, |i| self.stats[i].moments))
    }

    /// The candidate regions of `window` (as [`Labeller::label_scored`] finds them) that
    /// [`led_score`] rates highest, best first, at most `out`'s capacity of them, into `out`
    /// (cleared first; nothing on an overflow). No allocation while `out` has its capacity.
    pub(crate) fn top_scored(
        &mut self,
        image: &[u8],
        stride: usize,
        window: Window,
        threshold: u8,
        areas: std::ops::RangeInclusive<u32>,
        out: &mut Vec<(f64, RawMoments)>,
    ) {
        let k = out.capacity();
        out.clear();
        if k == 0 || self.scan_window(image, stride, window, threshold) != Scanned::Regions {
            return;
        }
        self.gather(image, stride, &areas);
        for i in 0..self.len {
            if self.parent[i] as usize != i || !areas.contains(&self.count[i]) {
                continue;
            }
            let c = &self.stats[i];
            let score = led_score(c, threshold);
            // Insertion into the short sorted list (ties keep scan order).
            let at = out
                .iter()
                .position(|(s, _)| score > *s)
                .unwrap_or(out.len());
            if at < k {
                if out.len() == k {
                    out.pop();
                }
                out.insert(at, (score, c.moments));
            }
        }
    }

    /// After a successful scan: flattens the table and sums each candidate region's moments,
    /// peak and saturated pixels (regions of `areas` pixels only).
    fn gather(&mut self, image: &[u8], stride: usize, areas: &std::ops::RangeInclusive<u32>) {
        self.flatten();
        let n = self.len;
        // The candidates' moments, peak and saturated pixels, run by run (a region's root is
        // its first run, so it is reset before any other run of the region adds to it).
        for i in 0..n {
            let root = self.parent[i] as usize;
            if !areas.contains(&self.count[root]) {
                continue;
            }
            if root == i {
                self.stats[i] = Candidate::default();
            }
            let run = self.runs[i];
            let start = run.v as usize * stride;
            self.stats[root].add(run, &image[start + run.s as usize..start + run.e as usize]);
        }
    }

    /// Points every run at its root, counts the pixels of each region and the regions.
    fn flatten(&mut self) {
        let mut regions = 0;
        for i in 0..self.len {
            // parent[i] ≤ i, and every run before i already points at its root.
            let root = self.parent[self.parent[i] as usize] as usize;
            self.parent[i] = root as u32;
            let len = self.runs[i].e - self.runs[i].s;
            if root == i {
                self.count[i] = len;
                regions += 1;
            } else {
                self.count[root] += len;
            }
        }
        self.last_regions = regions;
    }

    /// Flattens the forest, counts the pixels of each region and sums the moments of the
    /// largest (the first in scan order on a tie).
    fn largest(&mut self) -> RawMoments {
        let n = self.len;
        let (mut best, mut best_count, mut regions) = (0usize, 0u32, 0u32);
        for i in 0..n {
            // parent[i] ≤ i, and every run before i already points at its root.
            let root = self.parent[self.parent[i] as usize] as usize;
            self.parent[i] = root as u32;
            let len = self.runs[i].e - self.runs[i].s;
            if root == i {
                self.count[i] = len;
                regions += 1;
            } else {
                self.count[root] += len;
            }
        }
        for i in 0..n {
            // Roots in scan order; strictly more pixels to displace an earlier one.
            if self.parent[i] as usize == i && self.count[i] > best_count {
                (best, best_count) = (i, self.count[i]);
            }
        }
        self.last_regions = regions;
        let mut m = RawMoments::default();
        if best_count == 0 {
            return m;
        }
        // The region's runs start at its root (its first run).
        for i in best..n {
            if self.parent[i] as usize == best {
                let r = self.runs[i].moments();
                m.m00 += r.m00;
                m.m10 += r.m10;
                m.m01 += r.m01;
                m.m20 += r.m20;
                m.m11 += r.m11;
                m.m02 += r.m02;
            }
        }
        m
    }
}

impl fmt::Debug for Labeller {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Labeller")
            .field("capacity", &self.capacity())
            .field("overflows", &self.overflows)
            .field("last_regions", &self.last_regions)
            .finish_non_exhaustive()
    }
}

impl PartialEq for Labeller {
    fn eq(&self, other: &Self) -> bool {
        (self.capacity(), self.overflows, self.last_regions)
            == (other.capacity(), other.overflows, other.last_regions)
    }
}

/// The run table is full.
struct Full;

/// Where the tracked blob was, for [`Selection::Scored`] inside the tracking window: a
/// candidate's score is weighted by `exp(−(d/gate)²)`, `d` its distance from there, so that a
/// brighter or larger light entering the window does not take the track from the LED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Near {
    pub(crate) u_px: f64,
    pub(crate) v_px: f64,
    pub(crate) gate_px: f64,
}

impl Near {
    /// The weight of a candidate centred at `(u, v)`, in (0, 1].
    fn weight(&self, u: f64, v: f64) -> f64 {
        let d = (u - self.u_px).hypot(v - self.v_px) / self.gate_px.max(1.0);
        let w = (-d * d).exp();
        if w.is_finite() { w } else { 0.0 }
    }
}

/// What [`Selection::Scored`] knows of a candidate region: its moments, its brightest level,
/// its saturated pixels and its bounding box (absolute px, half open).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Candidate {
    /// Raw moments of the region's pixels.
    pub moments: RawMoments,
    /// Brightest grey level.
    pub peak: u8,
    /// Pixels at 255.
    pub saturated: u32,
    /// First column.
    pub u_min: u32,
    /// One past the last column.
    pub u_end: u32,
    /// First row.
    pub v_min: u32,
    /// One past the last row.
    pub v_end: u32,
}

impl Default for Candidate {
    fn default() -> Self {
        Self {
            moments: RawMoments::default(),
            peak: 0,
            saturated: 0,
            u_min: u32::MAX,
            u_end: 0,
            v_min: u32::MAX,
            v_end: 0,
        }
    }
}

impl Candidate {
    /// Adds a run `s..e` of row `v` whose pixels are `px`.
    #[inline]
    fn add(&mut self, run: Run, px: &[u8]) {
        let r = run.moments();
        let m = &mut self.moments;
        m.m00 += r.m00;
        m.m10 += r.m10;
        m.m01 += r.m01;
        m.m20 += r.m20;
        m.m11 += r.m11;
        m.m02 += r.m02;
        self.peak = self.peak.max(px.iter().copied().max().unwrap_or(0));
        self.saturated += px.iter().filter(|&&p| p == u8::MAX).count() as u32;
        self.u_min = self.u_min.min(run.s);
        self.u_end = self.u_end.max(run.e);
        self.v_min = self.v_min.min(run.v);
        self.v_end = self.v_end.max(run.v + 1);
    }
}

/// Regions smaller than this many pixels have too few for their shape to mean anything:
/// [`led_score`] rates them by size and brightness alone.
pub const MIN_SHAPE_AREA_PX: u64 = 9;

/// Beyond this many pixels a region scores no higher for being larger: a 10 mm LED about a
/// metre away, bloom included. Up to it, a larger spot is a steadier target (and the LED at
/// working range is larger than a floor highlight); beyond it, shape and brightness decide, so
/// that a big bright patch (a window, a lamp) does not win by size alone.
pub const SIZE_SATURATION_PX: u64 = 400;

/// The part of `|ln e|` of [`led_score`]'s ellipticity that costs nothing (plus a pixel's
/// worth of the box).
pub const ELLIPTICITY_SLACK: f64 = 0.05;

/// How fast [`led_score`]'s ellipticity falls beyond the slack.
const ELLIPTICITY_STEEPNESS: f64 = 6.0;

/// How much a bright region looks like the LED, for [`Selection::Scored`]: the product of
///
/// - **size**, `√min(area, SIZE_SATURATION_PX)` ([`SIZE_SATURATION_PX`]);
/// - **core**, 1 when a pixel is saturated (a lit LED's core is at 255 whatever the exposure),
///   else `0.1 + 0.4·(peak − threshold)/(255 − threshold)`: a patch that only just clears the
///   threshold (a lit wall, the crest of an illumination gradient) counts for little;
/// - **roundness**, `½ + ½·minor/major` of the equivalent ellipse (eq 3.46): a disc 1, a lamp
///   tube or a streak towards ½ — never 0, since an elongated target is a real target;
/// - **fill**, `area / (π·a·b)` with `a`, `b` the ellipse's semi-axes, at most 1: a filled disc
///   or rectangle ≈ 1, a ragged cluster (speckle at a gradient's edge) less;
/// - **ellipticity**, `exp(−6·max(0, |ln e| − slack))` with `e` the bounding box's area over
///   the box the equivalent ellipse predicts (`4√μ20 × 4√μ02`), and `slack` =
///   [`ELLIPTICITY_SLACK`] + 1/√area for the whole-pixel box of a small disc: 1 for a disc or an ellipse at any angle, ≈ 0.25 for an upright rectangle (its box
///   is only 0.87 of the prediction each way) and ≈ 0.12 for one at 45° (1.22 each way) —
///   window panes and ceiling panels are rectangles, LEDs are not.
///
/// Regions of fewer than [`MIN_SHAPE_AREA_PX`] pixels get roundness, fill and ellipticity 1.
/// Never NaN.
pub fn led_score(c: &Candidate, threshold: u8) -> f64 {
    let Some(shape) = c.moments.shape() else {
        return 0.0;
    };
    let area = c.moments.m00 as f64;
    let size = (c.moments.m00.min(SIZE_SATURATION_PX) as f64).sqrt();
    let core = if c.saturated > 0 {
        1.0
    } else {
        let span = f64::from(u8::MAX - threshold).max(1.0);
        0.1 + 0.4 * (f64::from(c.peak.saturating_sub(threshold)) / span).min(1.0)
    };
    let shape_term = if c.moments.m00 < MIN_SHAPE_AREA_PX || shape.major_axis_px <= 0.0 {
        1.0
    } else {
        let ellipse = std::f64::consts::PI * shape.major_axis_px * shape.minor_axis_px;
        let fill = if ellipse > 0.0 {
            (area / ellipse).min(1.0)
        } else {
            0.0
        };
        let roundness = 0.5 + 0.5 * shape.minor_axis_px / shape.major_axis_px;
        let box_u = f64::from(c.u_end.saturating_sub(c.u_min));
        let box_v = f64::from(c.v_end.saturating_sub(c.v_min));
        let predicted_u = 4.0 * shape.mu20_px2.max(0.0).sqrt();
        let predicted_v = 4.0 * shape.mu02_px2.max(0.0).sqrt();
        let deviation = ((box_u / predicted_u) * (box_v / predicted_v)).ln().abs();
        // A small disc's box is whole pixels, up to about a pixel off the prediction each
        // way: a relative slack of one over its diameter, ~√area.
        let slack = ELLIPTICITY_SLACK + 1.0 / area.sqrt();
        let ellipticity = (-ELLIPTICITY_STEEPNESS * (deviation - slack).max(0.0)).exp();
        let ellipticity = if ellipticity.is_finite() {
            ellipticity
        } else {
            0.0
        };
        roundness * fill * ellipticity
    };
    let score = size * core * shape_term;
    if score.is_finite() { score } else { 0.0 }
}

/// Bit `k` set when `px[k]` is strictly brighter than `threshold` (at most 64 pixels).
#[inline(always)]
fn bright_bits(px: &[u8], threshold: u8) -> u64 {
    debug_assert!(px.len() <= 64);
    px.iter()
        .enumerate()
        .fold(0u64, |m, (k, &p)| m | (u64::from(p > threshold) << k))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs of a one-row image, as `(s, e)` pairs.
    fn runs_of(px: &[u8], u0: u32, threshold: u8) -> Vec<(u32, u32)> {
        let mut l = Labeller::new(1024);
        assert!(l.row_runs(px, u0, 0, threshold).is_ok());
        l.runs[..l.len].iter().map(|r| (r.s, r.e)).collect()
    }

    #[test]
    fn runs_cross_chunk_boundaries_and_end_at_the_row_end() {
        let mut row = vec![0u8; 200];
        row[0..3].fill(255); // at the start
        row[60..70].fill(255); // across the first chunk boundary
        row[127] = 255; // the last pixel of chunk 1
        row[128..130].fill(255); // …continued in chunk 2
        row[150] = 255; // a single pixel
        row[190..200].fill(255); // to the end, in the tail
        assert_eq!(
            runs_of(&row, 7, 100),
            [(7, 10), (67, 77), (134, 137), (157, 158), (197, 207)]
        );
        // A whole bright 64-pixel chunk followed by a dark one ends at the chunk edge.
        let mut row = vec![0u8; 192];
        row[64..128].fill(255);
        assert_eq!(runs_of(&row, 0, 0), [(64, 128)]);
        assert_eq!(runs_of(&[255; 64], 0, 0), [(0, 64)]);
        assert_eq!(runs_of(&[0; 64], 0, 0), []);
    }

    #[test]
    fn run_moments_are_the_pixel_sums() {
        for (v, s, e) in [
            (0u32, 0u32, 1u32),
            (3, 0, 10),
            (4095, 4000, 4096),
            (7, 5, 6),
        ] {
            let mut expected = RawMoments::default();
            for u in s..e {
                expected.add_pixel(u.into(), v.into());
            }
            assert_eq!(Run { v, s, e }.moments(), expected, "{v} {s}..{e}");
        }
        assert_eq!(sum_of_squares_below(0), 0);
        assert_eq!(sum_of_squares_below(1), 0);
        assert_eq!(sum_of_squares_below(4), 14);
    }

    #[test]
    fn selection_names_round_trip() {
        for s in [
            Selection::Global,
            Selection::Largest,
            Selection::Tracking,
            Selection::Scored,
        ] {
            assert_eq!(s.to_string().parse::<Selection>(), Ok(s));
        }
        assert_eq!(Selection::default(), Selection::Global);
        let err = "Largest".parse::<Selection>().unwrap_err();
        assert_eq!(
            err.to_string(),
            "segment.selection = \"Largest\" is not one of \"global\" (thesis), \"largest\", \"tracking\" or \"scored\""
        );
    }
}
