//! What opening one iceoryx2 route (a publisher and a notifier to another endpoint's inbox)
//! costs, by fleet sizing: one process opens `ROUTES` receivers' inboxes and then one sender
//! that prepares a route to each, and prints the wall time per route until all are open.
//! Usage: `route_open_cost FLEET_PROCESSES MAX_MESSAGE_BYTES` (e.g. `66 41024`, the sizing of
//! 64 robots on a 100x100 map).

use std::time::{Duration, Instant};

use wire::transport::iceoryx2::{Iceoryx2Mailbox, Iceoryx2Sizing};

/// Routes opened per measurement.
const ROUTES: usize = 16;

fn main() -> std::process::ExitCode {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let [processes, bytes] = args[..] else {
        eprintln!("usage: route_open_cost FLEET_PROCESSES MAX_MESSAGE_BYTES");
        return std::process::ExitCode::from(2);
    };
    let sizing = Iceoryx2Sizing::for_fleet(processes, bytes);
    let fleet = format!("route-cost-{}", std::process::id());
    let receivers: Vec<Iceoryx2Mailbox> =
        (0..ROUTES).filter_map(|i| Iceoryx2Mailbox::open(&fleet, &format!("receiver-{i}"), sizing).ok()).collect();
    let Ok(sender) = Iceoryx2Mailbox::open(&fleet, "sender", sizing) else {
        eprintln!("route_open_cost: the sender could not open its inbox");
        return std::process::ExitCode::FAILURE;
    };
    let started = Instant::now();
    for i in 0..receivers.len() {
        if let Err(error) = sender.prepare(&format!("receiver-{i}"), true) {
            eprintln!("route_open_cost: {error}");
            return std::process::ExitCode::FAILURE;
        }
    }
    while sender.routes_being_prepared() > 0 && started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(1));
    }
    let ms = started.elapsed().as_secs_f64() * 1000.0;
    println!(
        "sizing for {processes} processes, {bytes} B messages: {} routes in {ms:.0} ms, {:.1} ms per route",
        receivers.len(),
        ms / receivers.len() as f64
    );
    std::process::ExitCode::SUCCESS
}
