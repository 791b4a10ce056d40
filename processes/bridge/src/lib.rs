//! The bridge's library: the serial link to the robot's main controller (port, reconnect, watchdog, acks), without shared memory.
#![warn(missing_docs)]
