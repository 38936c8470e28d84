use levsim::ipc::clock::*;
fn main() {
    let r = setup_realtime(RtRequest::default());
    eprintln!("{r}");
    let mut v = Vec::new();
    let t0 = now_ns() + 1_000_000;
    for k in 0..5000u64 {
        let t = t0 + k * 200_000;
        sleep_until_ns(t);
        v.push(now_ns() - t);
    }
    v.sort();
    let p = |q: f64| v[((v.len() as f64 - 1.0) * q) as usize] as f64 / 1e3;
    println!(
        "lateness µs p50 {:.1} p90 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}",
        p(0.5),
        p(0.9),
        p(0.99),
        p(0.999),
        p(1.0)
    );
}
