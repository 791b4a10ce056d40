//! momac's cross-crate and end-to-end tests live in `tests/tests/`. They run the real thing:
//! iceoryx2 shared memory here, the process binaries once they exist. Each test isolates its
//! iceoryx2 resources with its own prefix and root path so tests run in parallel.
