//! `levsim-replay`: see [`levsim::app::replay`].
fn main() {
    levsim::app::replay::main(std::env::args().collect());
}
