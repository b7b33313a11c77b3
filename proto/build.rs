//! Compiles `swarmgear/v1/{swarmgear,studies}.proto` (and the vendored `google/longrunning` and
//! `google/rpc` files they import) with protox (pure Rust, no system `protoc`), writes
//! the encoded file descriptor set to OUT_DIR for server reflection, and generates the prost
//! messages and tonic client/server with tonic-prost-build.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?);
    for dir in ["swarmgear/v1", "google/longrunning", "google/rpc"] {
        println!("cargo:rerun-if-changed={}", root.join(dir).display());
    }

    let mut compiler = protox::Compiler::new([&root])?;
    compiler.include_imports(true).include_source_info(true);
    compiler.open_files(["swarmgear/v1/swarmgear.proto", "swarmgear/v1/studies.proto"])?;

    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out_dir.join("swarmgear_descriptor.bin"), compiler.encode_file_descriptor_set())?;

    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .compile_fds(compiler.file_descriptor_set())?;
    Ok(())
}
