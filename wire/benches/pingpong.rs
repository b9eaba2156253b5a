//! Round trip of a 256-byte payload between two threads of one process, four ways, in one run:
//!
//! - `iceoryx2_mailbox`: two [`Iceoryx2Mailbox`]es (what a fleet process uses on one host);
//! - `iceoryx2_bare`: a bare iceoryx2 publish-subscribe + event ping-pong (the floor);
//! - `tcp_mailbox`: two [`TcpMailbox`]es on loopback;
//! - `tcp_bare`: a bare blocking `std::net::TcpStream` ping-pong with `TCP_NODELAY` (the floor).
//!
//! The ratio mailbox/bare per transport is the transport's overhead. Run with
//! `cargo bench -p wire --bench pingpong`; results are in docs/results/benchmarks.md.

// A benchmark is test code: a failed setup should stop it loudly.
#![allow(clippy::expect_used)]

use std::hint::black_box;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use iceoryx2::prelude::*;
use wire::frame::{MAGIC, PROTOCOL_VERSION};
use wire::transport::iceoryx2::{Iceoryx2Mailbox, Iceoryx2Sizing};
use wire::transport::tcp::TcpMailbox;

const PAYLOAD: usize = 256;
const SIZING: Iceoryx2Sizing = Iceoryx2Sizing { max_processes: 4, max_payload_bytes: 4096, subscriber_buffer: 4 };

/// A 256-byte frame with a valid header (the TCP mailbox checks it), or a header-only frame
/// that tells the echo side to stop.
fn frame(len: usize) -> Vec<u8> {
    let mut bytes = vec![0u8; len];
    bytes[..4].copy_from_slice(&MAGIC);
    bytes[4..6].copy_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    bytes
}

fn current_thread_runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().expect("a tokio runtime")
}

fn iceoryx2_mailbox(c: &mut Criterion, fleet: &str) {
    let echo_fleet = fleet.to_owned();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let echo = std::thread::spawn(move || {
        let runtime = current_thread_runtime();
        runtime.block_on(async {
            let mut pong = Iceoryx2Mailbox::open_async(&echo_fleet, "pong", SIZING).await.expect("open pong");
            let _ = ready_tx.send(());
            while let Some(payload) = pong.recv().await {
                if payload.is_empty() {
                    break;
                }
                pong.send("ping", payload).expect("echo");
            }
        });
    });
    let runtime = current_thread_runtime();
    let mut ping = runtime.block_on(Iceoryx2Mailbox::open_async(fleet, "ping", SIZING)).expect("open ping");
    ready_rx.recv().expect("echo ready");
    let payload = vec![7u8; PAYLOAD];
    c.bench_function("pingpong_256B/iceoryx2_mailbox", |b| {
        b.iter(|| {
            ping.send("pong", payload.clone()).expect("ping");
            black_box(runtime.block_on(ping.recv()).expect("pong"))
        })
    });
    ping.send("pong", Vec::new()).expect("stop");
    echo.join().expect("echo thread");
}

fn iceoryx2_bare(c: &mut Criterion, fleet: &str) {
    type Svc = ipc::Service;
    /// One side's ports: publish to `to`, subscribe and listen on `me`.
    struct Side {
        publisher: iceoryx2::port::publisher::Publisher<Svc, [u8], ()>,
        notifier: iceoryx2::port::notifier::Notifier<Svc>,
        subscriber: iceoryx2::port::subscriber::Subscriber<Svc, [u8], ()>,
        listener: iceoryx2::port::listener::Listener<Svc>,
        _node: Node<Svc>,
    }
    fn side(fleet: &str, me: &str, to: &str) -> Side {
        let node = NodeBuilder::new().create::<Svc>().expect("node");
        let pubsub = |name: &str| {
            node.service_builder(&ServiceName::new(&format!("{fleet}/bare/{name}")).expect("name"))
                .publish_subscribe::<[u8]>()
                .open_or_create()
                .expect("pubsub service")
        };
        let event = |name: &str| {
            node.service_builder(&ServiceName::new(&format!("{fleet}/bare-wake/{name}")).expect("name"))
                .event()
                .open_or_create()
                .expect("event service")
        };
        let publisher = pubsub(to).publisher_builder().initial_max_slice_len(PAYLOAD).create().expect("publisher");
        let notifier = event(to).notifier_builder().create().expect("notifier");
        let subscriber = pubsub(me).subscriber_builder().create().expect("subscriber");
        let listener = event(me).listener_builder().create().expect("listener");
        Side { publisher, notifier, subscriber, listener, _node: node }
    }
    fn send(side: &Side, payload: &[u8]) {
        let sample = side.publisher.loan_slice_uninit(payload.len()).expect("loan");
        sample.write_from_slice(payload).send().expect("send");
        side.notifier.notify().expect("notify");
    }
    /// Waits for the next sample; returns its length.
    fn receive(side: &Side) -> usize {
        loop {
            if let Some(sample) = side.subscriber.receive().expect("receive") {
                return sample.payload().len();
            }
            side.listener.blocking_wait(|_| {}).expect("wait");
        }
    }

    let echo_fleet = fleet.to_owned();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
    let echo = std::thread::spawn(move || {
        let pong = side(&echo_fleet, "pong", "ping");
        let _ = ready_tx.send(());
        let _ = go_rx.recv();
        let payload = vec![7u8; PAYLOAD];
        while receive(&pong) != 0 {
            send(&pong, &payload);
        }
    });
    ready_rx.recv().expect("echo ready");
    let ping = side(fleet, "ping", "pong");
    let _ = go_tx.send(());
    let payload = vec![7u8; PAYLOAD];
    c.bench_function("pingpong_256B/iceoryx2_bare", |b| {
        b.iter(|| {
            send(&ping, &payload);
            black_box(receive(&ping))
        })
    });
    send(&ping, &[]);
    echo.join().expect("echo thread");
}

fn tcp_mailbox(c: &mut Criterion) {
    let (addr_tx, addr_rx) = std::sync::mpsc::channel::<SocketAddr>();
    let (ping_tx, ping_rx) = std::sync::mpsc::channel::<SocketAddr>();
    let echo = std::thread::spawn(move || {
        let runtime = current_thread_runtime();
        runtime.block_on(async {
            let mut pong = TcpMailbox::open("127.0.0.1:0".parse().expect("address"), None).await.expect("open pong");
            let _ = addr_tx.send(pong.local_addr());
            let ping = ping_rx.recv().expect("ping address");
            while let Some(frame) = pong.recv().await {
                if frame.len() == 6 {
                    break;
                }
                pong.send(ping, frame).expect("echo");
            }
        });
    });
    let runtime = current_thread_runtime();
    let mut ping = runtime.block_on(TcpMailbox::open("127.0.0.1:0".parse().expect("address"), None)).expect("open ping");
    let pong = addr_rx.recv().expect("pong address");
    let _ = ping_tx.send(ping.local_addr());
    let payload = frame(PAYLOAD);
    c.bench_function("pingpong_256B/tcp_mailbox", |b| {
        b.iter(|| {
            ping.send(pong, payload.clone()).expect("ping");
            black_box(runtime.block_on(ping.recv()).expect("pong"))
        })
    });
    ping.send(pong, frame(6)).expect("stop");
    // The writer task runs on this current-thread runtime: drive it until the echo side stops.
    while !echo.is_finished() {
        runtime.block_on(async { tokio::time::sleep(Duration::from_millis(1)).await });
    }
    echo.join().expect("echo thread");
}

fn tcp_bare(c: &mut Criterion) {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = listener.local_addr().expect("address");
    let echo = std::thread::spawn(move || {
        let (mut stream, _) = listener.accept().expect("accept");
        stream.set_nodelay(true).expect("nodelay");
        let mut buffer = [0u8; PAYLOAD];
        while stream.read_exact(&mut buffer).is_ok() {
            if stream.write_all(&buffer).is_err() {
                break;
            }
        }
    });
    let mut stream = TcpStream::connect(addr).expect("connect");
    stream.set_nodelay(true).expect("nodelay");
    let payload = [7u8; PAYLOAD];
    let mut buffer = [0u8; PAYLOAD];
    c.bench_function("pingpong_256B/tcp_bare", |b| {
        b.iter(|| {
            stream.write_all(&payload).expect("write");
            stream.read_exact(&mut buffer).expect("read");
            black_box(buffer[0])
        })
    });
    drop(stream);
    echo.join().expect("echo thread");
}

fn pingpong(c: &mut Criterion) {
    let fleet = format!("wire-bench-{}", std::process::id());
    iceoryx2_mailbox(c, &fleet);
    iceoryx2_bare(c, &fleet);
    tcp_mailbox(c);
    tcp_bare(c);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    targets = pingpong
}
criterion_main!(benches);
