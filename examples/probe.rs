use levsim::model::*;
fn main() {
    let p = params::Params::default();
    let c = electrical::GroupCircuit::new(&p);
    let g = geometry::Geometry::new(&p);
    let m = mechanics::Mechanics::new(&p);
    let s = setup::Setup::compute(&p, &c, &g, &m);
    println!("{:#?}", s);
}
