//! With the `train` feature: bake libtorch's folder into the binaries' run path, so that they (and every
//! test binary) start without LD_LIBRARY_PATH. torch-sys declares `links = "tch"`, hence the name.
fn main() {
    if let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    }
}
