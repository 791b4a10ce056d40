//! The robot body: motors, platform, arm, servos and the servo nodes that drive them (stub).
