//! Message-sequence tests of the autopilot against a kinematic plant.
