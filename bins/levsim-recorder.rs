//! `levsim-recorder`: see [`levsim::app::recorder`].
fn main() -> std::process::ExitCode {
    levsim::app::recorder::main(std::env::args().collect())
}
