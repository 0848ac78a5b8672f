//! FMU TrajectoryGenerator
