//! `levsim-serial`: see [`levsim::app::serial`].
fn main() {
    levsim::app::serial::main(std::env::args().collect());
}
