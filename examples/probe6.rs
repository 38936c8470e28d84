use levsim::ipc::services::{Ipc, Status};
fn main() {
    let ipc = Ipc::new("solo4", "probe").unwrap();
    let st = ipc.subscriber::<Status>().unwrap();
    let t = std::time::Instant::now();
    while t.elapsed().as_secs() < 8 {
        st.drain(|s| println!("{} {} {}", s.tick, s.rtt_p99_ns, s.lockstep))
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}
