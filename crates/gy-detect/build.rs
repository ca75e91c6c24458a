//! Embed the shipped model (models/gy-sim.safetensors) when the checkout has it: `shipped`
//! then serves it from the binary; without it the default detector reports that it is absent.

fn main() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/gy-sim.safetensors");
    println!("cargo:rerun-if-changed={}", path.display());
    println!("cargo::rustc-check-cfg=cfg(shipped_model)");
    if path.is_file() {
        println!("cargo:rustc-cfg=shipped_model");
    }
}
