//! `levsim`: see [`levsim::app::levsim`].
fn main() {
    levsim::app::levsim::main(std::env::args().collect());
}
