//! Core pinning and real-time priority. Both act on the calling thread (Linux applies
//! `sched_setaffinity`/`sched_setscheduler` with pid 0 to the caller); threads spawned afterwards
//! inherit them, so `Process::start` should run on the main thread before any other is spawned.

/// The `CLOCK_MONOTONIC` time, ns: the clock of every momac timestamp.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Pins the calling thread to `core`. A core this machine (or this process's affinity mask)
/// lacks is a warning naming the core and the count, and the process runs unpinned: a launch
/// file written for a bigger machine still starts. Returns the core pinned to.
pub(crate) fn pin_to(name: &str, core: usize) -> Option<usize> {
    let Some(ids) = core_affinity::get_core_ids() else {
        tracing::warn!("{name}: --cpu {core}: cannot read this machine's cores; running unpinned");
        return None;
    };
    let Some(id) = ids.iter().find(|c| c.id == core) else {
        let list: Vec<String> = ids.iter().map(|c| c.id.to_string()).collect();
        tracing::warn!(
            "{name}: --cpu {core}: this machine has {} usable core(s) ({}); running unpinned",
            ids.len(),
            list.join(", ")
        );
        return None;
    };
    if core_affinity::set_for_current(*id) {
        Some(core)
    } else {
        tracing::warn!(
            "{name}: --cpu {core}: sched_setaffinity failed ({}); running unpinned",
            std::io::Error::last_os_error()
        );
        None
    }
}

/// Switches the calling thread to SCHED_FIFO at `priority`. Not permitted (EPERM: no
/// CAP_SYS_NICE and no `rtprio` limit) is one warning and the process continues at normal
/// priority: a developer's machine runs the pipeline unprivileged. Returns whether it took.
pub(crate) fn set_fifo(name: &str, priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        return true;
    }
    let err = std::io::Error::last_os_error();
    if err.raw_os_error() == Some(libc::EPERM) {
        tracing::warn!(
            "{name}: --priority {priority}: SCHED_FIFO not permitted ({FIFO_NOT_PERMITTED}); running at normal priority"
        );
    } else {
        tracing::warn!(
            "{name}: --priority {priority}: sched_setscheduler(SCHED_FIFO) failed ({err}); running at normal priority"
        );
    }
    false
}

/// Why SCHED_FIFO is refused with EPERM, and what grants it.
pub const FIFO_NOT_PERMITTED: &str = "EPERM: needs CAP_SYS_NICE or an rtprio limit, e.g. `@momac - rtprio 99` in /etc/security/limits.conf";

/// Whether this user may run a thread at SCHED_FIFO `priority`: tried on a thread of its
/// own that ends at once, so the caller's scheduling is untouched.
///
/// # Errors
///
/// What `sched_setscheduler` said (EPERM: not permitted; EINVAL: no such priority).
pub fn try_fifo(priority: i32) -> std::io::Result<()> {
    std::thread::spawn(move || {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is a valid sched_param; pid 0 is the calling (throwaway) thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    })
    .join()
    .unwrap_or_else(|_| Err(std::io::Error::other("the probing thread panicked")))
}

/// The calling thread's scheduling policy and priority (`SCHED_OTHER` = 0, `SCHED_FIFO` = 1).
pub fn current_policy() -> (i32, i32) {
    // SAFETY: pid 0 is the calling thread; sched_getparam writes a valid sched_param.
    unsafe {
        let policy = libc::sched_getscheduler(0);
        let mut p = libc::sched_param { sched_priority: 0 };
        libc::sched_getparam(0, &mut p);
        (policy, p.sched_priority)
    }
}
