//! What a run needs from the operating system, below the FMU loader and the core: clocks, real-time
//! settings and latency statistics (`rt`), shared-memory mailboxes (`shm`, for isolated FMUs and
//! the emulated DAQ), and the loop's safety limits with the SIGINT/SIGTERM flag (`safety`).
pub mod rt;
pub mod safety;
pub mod shm;
