//! What the tasks share with `main`: the configuration and the frames, set up before copper
//! builds the tasks (a task's constructor only gets its RON `config`), and what comes back
//! out — frames emitted, the sink's histogram.

use std::sync::Mutex;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use momac_peer_frames::FrameSet;

use crate::report::E2eRecorder;
use momac_types::config::Config;

/// Frame buffers in the source's pool: more than the CopperLists (2) that can hold one.
pub const POOL_BUFFERS: usize = 8;

/// The run's inputs.
pub struct Setup {
    /// momac's configuration (`Config::load` of the configuration folder), as each process
    /// binary loads it.
    pub config: Config,
    /// The pre-rendered frames.
    pub frames: FrameSet,
}

static SETUP: OnceLock<Setup> = OnceLock::new();
static EMITTED: AtomicU64 = AtomicU64::new(0);
static ESTIMATES: [AtomicU64; 2] = [AtomicU64::new(0), AtomicU64::new(0)];
static E2E: Mutex<Option<E2eRecorder>> = Mutex::new(None);

/// Makes `setup` the run's (once, before the application is built).
pub fn install(setup: Setup) {
    if SETUP.set(setup).is_err() {
        panic!("setup installed twice");
    }
}

/// The run's inputs.
///
/// # Panics
///
/// Before [`install`]: `main` installs them before building the application.
pub fn get() -> &'static Setup {
    SETUP
        .get()
        .expect("setup::install before the copper application is built")
}

/// One more frame emitted.
pub fn count_emitted() {
    EMITTED.fetch_add(1, Ordering::Relaxed);
}

/// Frames emitted so far.
pub fn emitted() -> u64 {
    EMITTED.load(Ordering::Relaxed)
}

/// One more estimate out of triangulate, `valid` or not (not seen, no solution).
pub fn count_estimate(valid: bool) {
    ESTIMATES[usize::from(valid)].fetch_add(1, Ordering::Relaxed);
}

/// Estimates so far: (valid, all).
pub fn estimates() -> (u64, u64) {
    let [invalid, valid] = [0, 1].map(|i| ESTIMATES[i].load(Ordering::Relaxed));
    (valid, valid + invalid)
}

/// The sink's histogram, when the application stops.
pub fn hand_over(e2e: E2eRecorder) {
    *E2E.lock().unwrap_or_else(|p| p.into_inner()) = Some(e2e);
}

/// The histogram handed over (`None` if the sink never stopped).
pub fn take_e2e() -> Option<E2eRecorder> {
    E2E.lock().unwrap_or_else(|p| p.into_inner()).take()
}
