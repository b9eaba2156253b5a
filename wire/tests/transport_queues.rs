//! The transports' queue policies and dead-peer behaviour, through the public `Mailbox` (TCP)
//! and `Iceoryx2Mailbox` (iceoryx2) APIs.
//!
//! No assertion is about time: every wait is bounded (a hang fails the test) and every check is
//! functional (what was delivered, in which order, which error came back). Each iceoryx2 test
//! uses its own fleet name; mailboxes are dropped at the end of each test, which removes their
//! shared-memory files.

// Test helpers: a failed setup should stop the test loudly.
#![allow(clippy::expect_used)]

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use tokio::time::timeout;
use wire::messages::world_to_orchestrator;
use wire::transport::iceoryx2::{Iceoryx2Error, Iceoryx2Mailbox, Iceoryx2Sizing, OUTBOUND_CAPACITY};
use wire::transport::{tcp, Delivery, Directory, Mailbox};
use wire::{Endpoint, Message};

const SIZING: Iceoryx2Sizing = Iceoryx2Sizing { max_processes: 12, max_payload_bytes: 64 * 1024, subscriber_buffer: 12 };
const WAIT: Duration = Duration::from_secs(20);

fn fleet_name() -> String {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    format!("wire-queues-{}-{}", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed))
}

fn open_iceoryx2(fleet: &str, endpoint: &str) -> Iceoryx2Mailbox {
    match Iceoryx2Mailbox::open(fleet, endpoint, SIZING) {
        Ok(mailbox) => mailbox,
        Err(e) => panic!("open {fleet}/{endpoint}: {e}"),
    }
}

async fn recv_iceoryx2(mailbox: &mut Iceoryx2Mailbox) -> u32 {
    match timeout(WAIT, mailbox.recv()).await {
        Ok(Some(payload)) => u32::from_le_bytes(payload.try_into().expect("a 4-byte test payload")),
        Ok(None) => panic!("mailbox {} closed", mailbox.endpoint()),
        Err(_) => panic!("timed out waiting for a message on {}", mailbox.endpoint()),
    }
}

/// A numbered message (the number rides in the `pid` field).
fn numbered(n: u32) -> Message {
    Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { pid: n })
}

fn number(message: &Message) -> u32 {
    match message {
        Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { pid }) => *pid,
        other => panic!("unexpected message {other:?}"),
    }
}

async fn recv_number(mailbox: &mut Mailbox) -> (Endpoint, u32) {
    match timeout(WAIT, mailbox.recv()).await {
        Ok(Some(Ok(envelope))) => (envelope.from, number(&envelope.message)),
        Ok(Some(Err(e))) => panic!("bad frame: {e}"),
        Ok(None) => panic!("mailbox {} closed", mailbox.endpoint()),
        Err(_) => panic!("timed out waiting for a message on {}", mailbox.endpoint()),
    }
}

/// Loopback addresses that were free a moment ago (the kernel does not hand a port out again
/// at once, so the race with other tests is harmless).
fn free_addresses(n: usize) -> Vec<SocketAddr> {
    let listeners: Vec<_> = (0..n).map(|_| std::net::TcpListener::bind("127.0.0.1:0").expect("bind loopback")).collect();
    listeners.iter().map(|l| l.local_addr().expect("local address")).collect()
}

fn tcp_directory(endpoints: &[Endpoint]) -> Directory {
    let addresses: BTreeMap<Endpoint, SocketAddr> = endpoints.iter().copied().zip(free_addresses(endpoints.len())).collect();
    Directory::Tcp { addresses, bind: None, key: None }
}

async fn open_tcp(me: Endpoint, directory: &Directory) -> Mailbox {
    match Mailbox::open(me, directory).await {
        Ok(mailbox) => mailbox,
        Err(e) => panic!("open {me}: {e}"),
    }
}

// ---------------------------------------------------------------- iceoryx2

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn iceoryx2_first_send_to_an_unknown_endpoint_returns_at_once_and_delivers() {
    let fleet = fleet_name();
    let sender = Iceoryx2Mailbox::open_async(&fleet, "robot-0", SIZING).await.expect("open sender");
    let mut receiver = Iceoryx2Mailbox::open_async(&fleet, "robot-1", SIZING).await.expect("open receiver");
    // Called on a runtime thread: the publisher for robot-1 does not exist yet, and `send`
    // must not wait for the IO thread to open it.
    for n in 0..100u32 {
        sender.send("robot-1", n.to_le_bytes().to_vec()).expect("first sends are queued");
    }
    for n in 0..100u32 {
        assert_eq!(recv_iceoryx2(&mut receiver).await, n);
    }
    // Ping-pong: each message is only sent after the previous one arrived, so each one has to
    // wake the other side's IO thread (no batching can hide a missed wake-up).
    let mut ping = sender;
    let mut pong = receiver;
    for n in 0..200u32 {
        ping.send("robot-1", n.to_le_bytes().to_vec()).expect("ping");
        assert_eq!(recv_iceoryx2(&mut pong).await, n);
        pong.send("robot-0", n.to_le_bytes().to_vec()).expect("pong");
        assert_eq!(recv_iceoryx2(&mut ping).await, n);
    }
}

/// Once a route is open, `send` publishes on the caller's thread while nothing is queued, and
/// queues behind a backlog (a full receiver) for the IO thread: bursts far larger than the
/// receiver's buffer, sent while it reads, switch between the two paths many times, and every
/// message still arrives once and in order.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn iceoryx2_direct_and_queued_sends_keep_the_send_order() {
    const BURST: u32 = 2_000;
    let fleet = fleet_name();
    let sender = open_iceoryx2(&fleet, "robot-0");
    let mut receiver = open_iceoryx2(&fleet, "robot-1");
    // The first message opens the route (on the IO thread); the rest can go direct.
    sender.send("robot-1", 0u32.to_le_bytes().to_vec()).expect("first send");
    assert_eq!(recv_iceoryx2(&mut receiver).await, 0);
    let mut next = 1u32;
    for _ in 0..5 {
        let first = next;
        for n in first..first + BURST {
            sender.send("robot-1", n.to_le_bytes().to_vec()).expect("send");
        }
        // Read half, then send the next burst while the rest may still be queued.
        for n in first..first + BURST / 2 {
            assert_eq!(recv_iceoryx2(&mut receiver).await, n);
        }
        for n in first + BURST..first + 2 * BURST {
            sender.send("robot-1", n.to_le_bytes().to_vec()).expect("send");
        }
        for n in first + BURST / 2..first + 2 * BURST {
            assert_eq!(recv_iceoryx2(&mut receiver).await, n);
        }
        next = first + 2 * BURST;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn iceoryx2_full_queue_refuses_reliable_messages_and_loses_none_it_accepted() {
    let fleet = fleet_name();
    let sender = open_iceoryx2(&fleet, "robot-0");
    let mut receiver = open_iceoryx2(&fleet, "robot-1");
    // The receiver does not read: its inbound channel, its subscriber buffer and then the
    // sender's outbound queue fill up, and the next reliable message is refused.
    let mut accepted = 0u32;
    let error = loop {
        match sender.send("robot-1", accepted.to_le_bytes().to_vec()) {
            Ok(()) => accepted += 1,
            Err(e) => break e,
        }
        assert!(accepted < 100_000, "the outbound queue never filled up");
    };
    assert!(matches!(error, Iceoryx2Error::QueueFull { capacity: OUTBOUND_CAPACITY, .. }), "unexpected error {error}");
    assert!(accepted as usize >= OUTBOUND_CAPACITY);
    // Everything accepted arrives, in order.
    for n in 0..accepted {
        assert_eq!(recv_iceoryx2(&mut receiver).await, n);
    }
    // Once drained, the queue accepts messages again.
    sender.send("robot-1", 7u32.to_le_bytes().to_vec()).expect("room again");
    assert_eq!(recv_iceoryx2(&mut receiver).await, 7);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn iceoryx2_droppable_messages_drop_the_oldest() {
    const SENT: u32 = 20_000;
    let fleet = fleet_name();
    let sender = open_iceoryx2(&fleet, "robot-0");
    let mut receiver = open_iceoryx2(&fleet, "robot-1");
    // Far more than the receiver's buffers plus the outbound queue hold while it does not read.
    for n in 0..SENT {
        sender.send_with("robot-1", n.to_le_bytes().to_vec(), Delivery::DropOldest).expect("droppable sends never fail on a full queue");
    }
    // What arrives is in order, ends with the newest message, and some old ones were dropped.
    let mut received = Vec::new();
    loop {
        let n = recv_iceoryx2(&mut receiver).await;
        received.push(n);
        if n == SENT - 1 {
            break;
        }
    }
    assert!(received.windows(2).all(|w| w[0] < w[1]), "droppable messages arrived out of order");
    assert!((received.len() as u32) < SENT, "nothing was dropped");
    // The queue's capacity's worth of the newest messages is there without a gap.
    let tail = &received[received.len() - OUTBOUND_CAPACITY..];
    assert!(tail.windows(2).all(|w| w[1] == w[0] + 1), "the newest messages have a gap");
}

// ---------------------------------------------------------------- TCP

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_first_send_to_a_peer_not_yet_listening_returns_at_once_and_delivers() {
    let directory = tcp_directory(&[Endpoint::World, Endpoint::Orchestrator]);
    let world = open_tcp(Endpoint::World, &directory).await;
    for n in 0..10 {
        world.send(Endpoint::Orchestrator, &numbered(n)).expect("queued while the peer starts");
    }
    // The peer starts listening within the connection patience.
    let mut orchestrator = open_tcp(Endpoint::Orchestrator, &directory).await;
    for n in 0..10 {
        assert_eq!(recv_number(&mut orchestrator).await, (Endpoint::World, n));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_full_queue_refuses_reliable_messages_and_droppable_ones_drop_the_oldest() {
    let robot = Endpoint::Robot(coord::coverage::Rank(0));
    let directory = tcp_directory(&[Endpoint::World, Endpoint::Orchestrator, robot]);
    let world = open_tcp(Endpoint::World, &directory).await;
    // Neither peer listens yet, so the writers wait (connection patience) and queues fill.
    for n in 0..tcp::OUTBOUND_CAPACITY as u32 {
        world.send(Endpoint::Orchestrator, &numbered(n)).expect("room in the queue");
    }
    let error = world.send(Endpoint::Orchestrator, &numbered(u32::MAX)).expect_err("the queue is full");
    assert!(error.is_queue_full(), "unexpected error {error}");

    let droppable = tcp::OUTBOUND_CAPACITY as u32 + 1000;
    for n in 0..droppable {
        world.send_droppable(robot, &numbered(n)).expect("droppable sends never fail on a full queue");
    }

    let mut orchestrator = open_tcp(Endpoint::Orchestrator, &directory).await;
    let mut robot_mailbox = open_tcp(robot, &directory).await;
    for n in 0..tcp::OUTBOUND_CAPACITY as u32 {
        assert_eq!(recv_number(&mut orchestrator).await, (Endpoint::World, n));
    }
    // Exactly the newest `OUTBOUND_CAPACITY` droppable messages arrive, in order.
    for n in droppable - tcp::OUTBOUND_CAPACITY as u32..droppable {
        assert_eq!(recv_number(&mut robot_mailbox).await, (Endpoint::World, n));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_dead_peer_fails_fast_and_does_not_stall_live_peers() {
    let dead = Endpoint::Robot(coord::coverage::Rank(1));
    let directory = tcp_directory(&[Endpoint::World, Endpoint::Orchestrator, dead]);
    let world = open_tcp(Endpoint::World, &directory).await;
    let mut orchestrator = open_tcp(Endpoint::Orchestrator, &directory).await;
    let mut victim = open_tcp(dead, &directory).await;

    world.send(dead, &numbered(0)).expect("peer is up");
    assert_eq!(recv_number(&mut victim).await, (Endpoint::World, 0));
    // Dropping the mailbox closes its listener and connections, as the kernel does for a
    // killed process.
    drop(victim);

    // The transport reports the peer down (bounded wait), without a message being sent.
    let mut reported = None;
    for _ in 0..2000 {
        if let Some(endpoint) = world.poll_peer_down() {
            reported = Some(endpoint);
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(reported, Some(dead), "the closed connection was not reported");

    // Sends to the dead peer either fail with PeerDown or are queued for one reconnection
    // attempt after the backoff; none of them delays the live peer's messages.
    let mut saw_peer_down = false;
    for n in 0..200 {
        match world.send(dead, &numbered(n)) {
            Ok(()) => {}
            Err(e) if e.is_peer_down() => saw_peer_down = true,
            Err(e) => panic!("unexpected error {e}"),
        }
        world.send(Endpoint::Orchestrator, &numbered(n)).expect("live peer");
        assert_eq!(recv_number(&mut orchestrator).await, (Endpoint::World, n));
    }
    assert!(saw_peer_down, "sends to the dead peer never failed fast");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_restarted_peer_at_the_same_address_is_reached_again() {
    let peer = Endpoint::Robot(coord::coverage::Rank(2));
    let directory = tcp_directory(&[Endpoint::World, peer]);
    let world = open_tcp(Endpoint::World, &directory).await;
    let mut first = open_tcp(peer, &directory).await;
    world.send(peer, &numbered(1)).expect("peer is up");
    assert_eq!(recv_number(&mut first).await, (Endpoint::World, 1));
    drop(first);

    // The dropped mailbox's listener closes when its accept task next runs; retry the bind
    // briefly (a real restart is a new process, whose predecessor's kernel closed everything).
    let mut second = None;
    for _ in 0..500 {
        match Mailbox::open(peer, &directory).await {
            Ok(mailbox) => {
                second = Some(mailbox);
                break;
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(10)).await,
        }
    }
    let mut second = second.expect("the address became free again");
    // Some sends may fail (PeerDown) or be lost while the old connection is found dead; a
    // later one reaches the new incarnation.
    let mut n = 100;
    loop {
        let _ = world.send(peer, &numbered(n));
        match timeout(Duration::from_millis(100), second.recv()).await {
            Ok(Some(Ok(envelope))) => {
                assert!(number(&envelope.message) >= 100);
                break;
            }
            Ok(Some(Err(e))) => panic!("bad frame: {e}"),
            Ok(None) => panic!("mailbox closed"),
            Err(_) => {}
        }
        n += 1;
        assert!(n < 100 + 200, "the restarted peer was never reached");
    }
}

/// Publishers start with room for small frames and grow for larger ones (a full-map token):
/// frames of every size up to the limit arrive whole and in order, small ones after large ones
/// too, from a prepared route and from one opened by the first send.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_larger_than_a_publishers_first_samples_arrive_whole() {
    let fleet = fleet_name();
    let mut receiver = open_iceoryx2(&fleet, "big-receiver");
    let prepared = open_iceoryx2(&fleet, "big-prepared");
    let unprepared = open_iceoryx2(&fleet, "big-unprepared");
    prepared.prepare("big-receiver", false).expect("prepare");
    let sizes = [1usize, 4000, 4097, 9000, 33_000, 64 * 1024, 10, 64 * 1024 - 1, 3];
    for sender in [&prepared, &unprepared] {
        for (i, size) in sizes.iter().enumerate() {
            let payload: Vec<u8> = (0..*size).map(|b| (b + i) as u8).collect();
            sender.send("big-receiver", payload).expect("send");
        }
        for (i, size) in sizes.iter().enumerate() {
            let got = match timeout(WAIT, receiver.recv()).await {
                Ok(Some(payload)) => payload,
                other => panic!("frame {i} ({size} bytes) did not arrive: {other:?}"),
            };
            assert_eq!(got.len(), *size, "frame {i}");
            assert!(got.iter().enumerate().all(|(b, v)| *v == (b + i) as u8), "frame {i} corrupted");
        }
    }
    assert!(matches!(prepared.send("big-receiver", vec![0; 64 * 1024 + 1]), Err(Iceoryx2Error::PayloadTooLarge { .. })));
}

/// A FAST token of about 1 KB numbered by its sequence number, big enough that a burst of them
/// fills the sockets' buffers.
fn numbered_token(n: u32) -> Message {
    use coord::coverage::fast::messages::{Epoch, FastMessage, Token};
    use coord::coverage::map::{CellState, CellUpdate};
    use coord::coverage::node::CoverageMessage;
    use coord::coverage::Rank;
    let updates = (0..200u16).map(|i| CellUpdate { cell: coord::grid::Cell::new(i, i), state: CellState::Visited }).collect();
    let token = Token {
        seq: u64::from(n),
        epoch: Epoch::INITIAL,
        round: 0,
        from: Rank(0),
        to: Rank(1),
        updates,
        full_map: None,
        complete_by: None,
    };
    Message::RobotToRobot(CoverageMessage::Fast(FastMessage::Token(token)))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_direct_and_queued_writes_keep_the_send_order_with_and_without_a_key() {
    use coord::coverage::fast::messages::FastMessage;
    use coord::coverage::node::CoverageMessage;
    const TOKENS: u32 = 8_000;
    let key = wire::transport::auth::FleetKey::from_bytes(b"a fleet secret of more than sixteen bytes").expect("a long key");
    for key in [None, Some(std::sync::Arc::new(key))] {
        let endpoints = [Endpoint::World, Endpoint::Orchestrator];
        let addresses: BTreeMap<Endpoint, SocketAddr> = endpoints.iter().copied().zip(free_addresses(2)).collect();
        let directory = Directory::Tcp { addresses, bind: None, key: key.clone() };
        let world = std::sync::Arc::new(open_tcp(Endpoint::World, &directory).await);
        let mut orchestrator = open_tcp(Endpoint::Orchestrator, &directory).await;
        // One sending thread: the first sends go through the writer task (not connected yet),
        // then directly while the sockets have room, then through the queue again once the
        // receiver, which starts late, lets the buffers fill.
        let sender = {
            let world = std::sync::Arc::clone(&world);
            tokio::task::spawn_blocking(move || {
                for n in 0..TOKENS {
                    loop {
                        match world.send(Endpoint::Orchestrator, &numbered_token(n)) {
                            Ok(()) => break,
                            Err(error) if error.is_queue_full() => std::thread::sleep(Duration::from_millis(1)),
                            Err(error) => panic!("send {n}: {error}"),
                        }
                    }
                }
            })
        };
        tokio::time::sleep(Duration::from_millis(200)).await;
        for n in 0..TOKENS {
            let envelope = match timeout(WAIT, orchestrator.recv()).await {
                Ok(Some(Ok(envelope))) => envelope,
                other => panic!("token {n} (key: {}): {other:?}", key.is_some()),
            };
            match envelope.message {
                Message::RobotToRobot(CoverageMessage::Fast(FastMessage::Token(token))) => {
                    assert_eq!(token.seq, u64::from(n), "out of order (key: {})", key.is_some())
                }
                other => panic!("unexpected {other:?}"),
            }
        }
        timeout(WAIT, sender).await.expect("the sender finishes").expect("the sender does not panic");
    }
}
