//! `levsim-plant`: see [`levsim::app::plant`].
fn main() {
    levsim::app::plant::main(std::env::args().collect());
}
