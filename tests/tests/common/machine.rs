//! The machine as a shared resource of a test binary's tests: each running launch holds a
//! share ([`Share::take`], taken by `Launch::start`); a measurement that the others' load
//! would spoil (a figure made of timing on a 2-core VM) takes it whole with [`alone`].

use std::cell::Cell;
use std::sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

/// Running launches share the machine (a read guard each); [`alone`] takes it whole.
static MACHINE: RwLock<()> = RwLock::new(());

thread_local! {
    /// This thread's test holds [`MACHINE`] exclusively: its own launches take no read guard.
    static ALONE: Cell<bool> = const { Cell::new(false) };
}

/// One running launch's share of the machine; released when dropped.
pub enum Share {
    Shared(#[allow(dead_code)] RwLockReadGuard<'static, ()>),
    Alone,
}

impl Share {
    /// Waits while a test has the machine [`alone`] (unless it is this thread's).
    pub fn take() -> Share {
        if ALONE.get() {
            Share::Alone
        } else {
            Share::Shared(MACHINE.read().unwrap_or_else(PoisonError::into_inner))
        }
    }
}

/// The machine to the calling test alone: waits for the running launches to end and holds
/// off new ones (std's RwLock lets no new reader in while a writer waits) until dropped.
pub struct Alone(#[allow(dead_code)] RwLockWriteGuard<'static, ()>);

impl Drop for Alone {
    fn drop(&mut self) {
        ALONE.set(false);
    }
}

pub fn alone() -> Alone {
    let guard = MACHINE.write().unwrap_or_else(PoisonError::into_inner);
    ALONE.set(true);
    Alone(guard)
}
