//! Compiles the FMI 2.0 logger shim: the logger callback is variadic (printf-style), which stable
//! Rust cannot define, so a few lines of C format the message and hand it to Rust.
fn main() {
    println!("cargo:rerun-if-changed=src/fmu/logger_shim.c");
    cc::Build::new().file("src/fmu/logger_shim.c").warnings(true).compile("harness_fmu_logger");
}
