//! Compiles the log's protobuf schemas (`proto/`) with protox, a protobuf compiler in Rust (no
//! `protoc` needed): the Rust types by prost-build, and the file descriptor set that every
//! protobuf channel of a log carries as its schema (MCAP's protobuf profile).

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = ["proto/foxglove.proto", "proto/fulcrum.proto"];
    for f in &files {
        println!("cargo:rerun-if-changed={f}");
    }
    let fds = protox::compile(files, ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    // The logs' copy without the comments (they are for the generated Rust's docs): a third of
    // the size, in every schema record of every log.
    let mut bare = fds.clone();
    for f in &mut bare.file {
        f.source_code_info = None;
    }
    std::fs::write(out.join("schemas.bin"), prost::Message::encode_to_vec(&bare))?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}
