use levsim::model::*;
fn main() {
    let p = params::Params::default();
    let sys = system::CoupledSystem::new(&p).unwrap();
    let t = std::time::Instant::now();
    let a = analysis::analyse(&sys, &levsim::control::config::Loops::default(), true);
    eprintln!("took {:?}", t.elapsed());
    let mut r = serde_json::to_value(&a.report).unwrap();
    r.as_object_mut().unwrap().remove("eigenvalues_rad_s");
    let labels = r["eigen_labels"].as_array().unwrap().iter().take(16).cloned().collect::<Vec<_>>();
    r["eigen_labels"] = serde_json::Value::Array(labels);
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
}
