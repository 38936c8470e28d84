//! `levsim-bridge`: see [`levsim::app::bridge`].
fn main() {
    levsim::app::bridge::main(std::env::args().collect());
}
