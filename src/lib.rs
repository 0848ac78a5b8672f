//! Root package: hosts the workspace-level integration tests in `tests/`.
