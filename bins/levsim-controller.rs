//! `levsim-controller`: see [`levsim::app::controller`].
fn main() {
    levsim::app::controller::main(std::env::args().collect());
}
