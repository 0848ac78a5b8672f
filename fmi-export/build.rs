//! Compiles the C test logger (tests/common/logger.c) and links it into the integration tests only: the
//! FMI logger is C-variadic, which stable Rust can call but not define. Nothing reaches the library.
fn main() {
    println!("cargo::rerun-if-changed=tests/common/logger.c");
    let objects = cc::Build::new().file("tests/common/logger.c").cargo_metadata(false).compile_intermediates();
    for obj in objects {
        println!("cargo::rustc-link-arg-tests={}", obj.display());
    }
}
