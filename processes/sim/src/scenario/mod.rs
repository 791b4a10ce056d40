//! Scenario files and the world around the robot: target motion and grasp (stub).
