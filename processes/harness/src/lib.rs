//! The one process harness every momac process runs on: iceoryx2 node and ports, event-driven loop, deadlines, pinning, heartbeat, stats, shutdown.
#![warn(missing_docs)]
