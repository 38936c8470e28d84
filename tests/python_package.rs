//! The Python package (python/, README "From Python") by its own pytest suite, against this
//! build's `levsim` binary: the export, the sampled plant against Φ, Γ, C, the bit-for-bit
//! lockstep reproduction, the recording reader against the official `mcap` reader, errors.
mod common;
use common::*;

#[test]
fn the_python_package_passes_its_tests() {
    let _s = serial();
    let installed = std::process::Command::new("python3")
        .args(["-c", "import levsim, pytest, numpy"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !installed {
        oracle_missing(
            "the levsim Python package (and pytest)",
            "python3 -m pip install --no-build-isolation ./python pytest",
        );
        return;
    }
    let out = std::process::Command::new("python3")
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/python/tests"))
        .env("LEVSIM_BIN", env!("CARGO_BIN_EXE_levsim"))
        // never import the source folder (it has no compiled module) instead of the package
        .current_dir(std::env::temp_dir())
        .output()
        .expect("python3 runs");
    println!("{}", text(&out.stdout));
    assert!(
        out.status.success(),
        "{} {}",
        text(&out.stdout),
        text(&out.stderr)
    );
}
