//! The serial protocol between the PC (bridge) and the robot's main controller (real or simulated): COBS framing, CRC-16, version handshake, sequence numbers, acknowledgements.
#![warn(missing_docs)]
