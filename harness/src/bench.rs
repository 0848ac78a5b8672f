//! `harness bench` (in progress).
