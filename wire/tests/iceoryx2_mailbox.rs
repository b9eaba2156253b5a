//! Integration tests of the iceoryx2 mailbox transport (same host, shared memory).
//!
//! Every test uses its own fleet name (process id + counter), so tests can run in parallel,
//! and every wait is bounded.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::time::timeout;
use wire::transport::iceoryx2::{cleanup_dead_nodes, Iceoryx2Mailbox, Iceoryx2Sizing};

const SIZING: Iceoryx2Sizing = Iceoryx2Sizing { max_processes: 12, max_payload_bytes: 64 * 1024, subscriber_buffer: 12 };

const WAIT: Duration = Duration::from_secs(10);

fn fleet_name() -> String {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    format!("wire-test-{}-{}", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed))
}

fn open(fleet: &str, endpoint: &str) -> Iceoryx2Mailbox {
    match Iceoryx2Mailbox::open(fleet, endpoint, SIZING) {
        Ok(mailbox) => mailbox,
        Err(e) => panic!("open {fleet}/{endpoint}: {e}"),
    }
}

async fn recv(mailbox: &mut Iceoryx2Mailbox) -> Vec<u8> {
    match timeout(WAIT, mailbox.recv()).await {
        Ok(Some(payload)) => payload,
        Ok(None) => panic!("mailbox {} closed", mailbox.endpoint()),
        Err(_) => panic!("timed out waiting for a message on {}", mailbox.endpoint()),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_mailboxes_exchange_both_ways() {
    let fleet = fleet_name();
    let mut world = open(&fleet, "world");
    let mut robot = open(&fleet, "robot-1");

    world.send("robot-1", b"hello robot".to_vec()).unwrap();
    assert_eq!(recv(&mut robot).await, b"hello robot");

    robot.send("world", b"hello world".to_vec()).unwrap();
    assert_eq!(recv(&mut world).await, b"hello world");

    // Several round trips, binary content, empty payload.
    for i in 0u32..20 {
        let payload: Vec<u8> = (0..=255u8).chain(i.to_le_bytes()).collect();
        world.send("robot-1", payload.clone()).unwrap();
        assert_eq!(recv(&mut robot).await, payload);
        robot.send("world", Vec::new()).unwrap();
        assert_eq!(recv(&mut world).await, Vec::<u8>::new());
    }

    // Messages to oneself work too.
    world.send("world", b"note to self".to_vec()).unwrap();
    assert_eq!(recv(&mut world).await, b"note to self");

    // Too large payloads are rejected up front.
    assert!(world.send("robot-1", vec![0; 64 * 1024 + 1]).is_err());

    // A message sent right before the sender is dropped is still delivered.
    let sender = open(&fleet, "short-lived");
    sender.send("world", b"last words".to_vec()).unwrap();
    drop(sender);
    assert_eq!(recv(&mut world).await, b"last words");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn eight_simultaneous_senders_and_a_large_payload_lose_nothing() {
    const SENDERS: usize = 8;
    const PER_SENDER: usize = 3;
    let fleet = fleet_name();
    let mut inbox = open(&fleet, "orchestrator");

    let senders: Vec<Iceoryx2Mailbox> = (0..SENDERS).map(|i| open(&fleet, &format!("robot-{i}"))).collect();
    // Open the publishers first, so the burst below really is simultaneous.
    for sender in &senders {
        sender.send("orchestrator", b"hello".to_vec()).unwrap();
    }
    for _ in 0..SENDERS {
        assert_eq!(recv(&mut inbox).await, b"hello");
    }

    let barrier = Arc::new(std::sync::Barrier::new(SENDERS));
    let large: Vec<u8> = (0..60 * 1024).map(|i| (i % 251) as u8).collect();
    let handles: Vec<_> = senders
        .into_iter()
        .enumerate()
        .map(|(i, sender)| {
            let barrier = Arc::clone(&barrier);
            let large = large.clone();
            std::thread::spawn(move || {
                barrier.wait();
                for n in 0..PER_SENDER {
                    sender.send("orchestrator", format!("{i}:{n}").into_bytes()).unwrap();
                }
                if i == 0 {
                    sender.send("orchestrator", large).unwrap();
                }
                sender
            })
        })
        .collect();
    // Keep the senders alive until everything is received.
    let senders: Vec<Iceoryx2Mailbox> = handles.into_iter().map(|h| h.join().unwrap()).collect();

    let mut next = [0usize; SENDERS];
    let mut got_large = false;
    for _ in 0..SENDERS * PER_SENDER + 1 {
        let payload = recv(&mut inbox).await;
        if payload.len() > 1000 {
            assert_eq!(payload, large, "large payload corrupted");
            assert_eq!(next[0], PER_SENDER, "large payload overtook sender 0's messages");
            got_large = true;
            continue;
        }
        let text = String::from_utf8(payload).unwrap();
        let (sender, n) = text.split_once(':').unwrap();
        let sender: usize = sender.parse().unwrap();
        let n: usize = n.parse().unwrap();
        assert_eq!(n, next[sender], "out of order from sender {sender}");
        next[sender] += 1;
    }
    assert!(got_large);
    assert_eq!(next, [PER_SENDER; SENDERS]);
    drop(senders);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn burst_larger_than_the_subscriber_buffer_loses_nothing() {
    const COUNT: u32 = 500;
    let fleet = fleet_name();
    let mut inbox = open(&fleet, "world");
    let sender = open(&fleet, "robot-0");

    // Far more messages than the subscriber buffer holds, sent without reading: the publisher
    // must wait for the receiver instead of dropping.
    for n in 0..COUNT {
        sender.send("world", n.to_le_bytes().to_vec()).unwrap();
    }
    for n in 0..COUNT {
        assert_eq!(recv(&mut inbox).await, n.to_le_bytes());
    }

    // Two mailboxes flooding each other at the same time must not deadlock.
    let mut a = inbox;
    let mut b = sender;
    for n in 0..COUNT {
        a.send("robot-0", n.to_le_bytes().to_vec()).unwrap();
        b.send("world", n.to_le_bytes().to_vec()).unwrap();
    }
    for n in 0..COUNT {
        assert_eq!(recv(&mut a).await, n.to_le_bytes());
        assert_eq!(recv(&mut b).await, n.to_le_bytes());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sending_to_a_missing_endpoint_neither_hangs_nor_panics() {
    let fleet = fleet_name();
    let mailbox = open(&fleet, "world");
    let started = Instant::now();
    let result = timeout(
        WAIT,
        tokio::task::spawn_blocking(move || {
            let results: Vec<_> = (0..50).map(|n| mailbox.send("robot-404", vec![n; 100])).collect();
            (mailbox, results)
        }),
    )
    .await;
    let (mut mailbox, results) = match result {
        Ok(Ok(v)) => v,
        Ok(Err(e)) => panic!("send task failed: {e}"),
        Err(_) => panic!("sending to a missing endpoint hung"),
    };
    // Ok (message lost) and Err are both acceptable; the call must just return.
    for result in results {
        if let Err(e) = result {
            eprintln!("send to missing endpoint returned: {e}");
        }
    }
    assert!(started.elapsed() < WAIT);

    // The mailbox still works afterwards.
    mailbox.send("world", b"still alive".to_vec()).unwrap();
    assert_eq!(recv(&mut mailbox).await, b"still alive");
    drop(mailbox);
}

#[test]
fn cleanup_dead_nodes_succeeds() {
    let cleaned = cleanup_dead_nodes().unwrap();
    eprintln!("cleaned {cleaned} dead nodes");
}

#[test]
fn open_rejects_invalid_names() {
    assert!(Iceoryx2Mailbox::open("", "world", SIZING).is_err());
    assert!(Iceoryx2Mailbox::open(&fleet_name(), "", SIZING).is_err());
    assert!(Iceoryx2Mailbox::open(&fleet_name(), &"x".repeat(300), SIZING).is_err());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkilled_receiver_does_not_block_senders() {
    let fleet = fleet_name();
    let mut parent = open(&fleet, "parent");
    // The victim is the `iceoryx2_victim` example, which `cargo test` builds beside the tests
    // (target/<profile>/examples).
    let exe = std::env::current_exe().unwrap();
    let examples = exe.parent().and_then(|deps| deps.parent()).unwrap().join("examples");
    let victim = examples.join("iceoryx2_victim");
    assert!(victim.is_file(), "{} is missing: cargo test builds it", victim.display());
    let mut child = std::process::Command::new(victim).arg(&fleet).stdout(std::process::Stdio::null()).spawn().unwrap();
    assert_eq!(recv(&mut parent).await, b"ready");

    // Open the parent's own publisher now: opening services later would let iceoryx2 clean up
    // the dead child on its own, and this test wants the sender to meet the stale subscriber.
    parent.send("parent", b"self".to_vec()).unwrap();
    assert_eq!(recv(&mut parent).await, b"self");
    // Deliver some messages to the victim (it never reads them), then SIGKILL it.
    for n in 0..5u8 {
        parent.send("victim", vec![n]).unwrap();
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    // Sending to the dead endpoint must stay non-blocking (the IO thread gives up on it after
    // about a second) and must not disturb other traffic.
    // The dead subscriber's buffer fills up, so the IO thread retries and, after about a
    // second, drops the queued messages and cleans up the dead node.
    let started = Instant::now();
    for n in 0..100u8 {
        let _ = parent.send("victim", vec![n]);
    }
    assert!(started.elapsed() < Duration::from_secs(2), "send blocked on a dead receiver");
    let until = Instant::now() + Duration::from_millis(1500);
    while Instant::now() < until {
        parent.send("parent", b"self".to_vec()).unwrap();
        assert_eq!(recv(&mut parent).await, b"self");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    let cleaned = cleanup_dead_nodes().unwrap();
    eprintln!("cleaned {cleaned} dead nodes after SIGKILL");

    // A new incarnation of the endpoint can open its inbox and receives new messages.
    let mut victim = open(&fleet, "victim");
    let deadline = Instant::now() + WAIT;
    loop {
        parent.send("victim", b"welcome back".to_vec()).unwrap();
        match timeout(Duration::from_millis(200), victim.recv()).await {
            Ok(Some(payload)) if payload == b"welcome back" => break,
            Ok(Some(_stale)) => {}
            Ok(None) => panic!("victim mailbox closed"),
            Err(_) => {}
        }
        assert!(Instant::now() < deadline, "new incarnation never received a message");
    }
    victim.send("parent", b"back".to_vec()).unwrap();
    assert_eq!(recv(&mut parent).await, b"back");
}

/// Polls `watcher`'s death reports until `deadline`; returns every endpoint reported.
async fn reports_until(watcher: &Iceoryx2Mailbox, deadline: Instant) -> Vec<String> {
    let mut reported = Vec::new();
    while Instant::now() < deadline {
        while let Some(endpoint) = watcher.poll_peer_down() {
            reported.push(endpoint);
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    reported
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dead_node_watch_reports_a_sigkilled_endpoint_once_and_nothing_else() {
    let fleet = fleet_name();
    let other_fleet = fleet_name();
    let mut parent = open(&fleet, "parent");
    let bystander = open(&fleet, "bystander");
    let exe = std::env::current_exe().unwrap();
    let victim = exe.parent().and_then(|deps| deps.parent()).unwrap().join("examples").join("iceoryx2_victim");
    assert!(victim.is_file(), "{} is missing: cargo test builds it", victim.display());
    // The same endpoint name in another fleet, killed too: it must not be taken for ours.
    let mut other_parent = open(&other_fleet, "parent");
    let mut ours = std::process::Command::new(&victim).arg(&fleet).stdout(std::process::Stdio::null()).spawn().unwrap();
    let mut theirs = std::process::Command::new(&victim).arg(&other_fleet).stdout(std::process::Stdio::null()).spawn().unwrap();
    assert_eq!(recv(&mut parent).await, b"ready");
    assert_eq!(recv(&mut other_parent).await, b"ready");
    parent.watch("victim");
    parent.watch("bystander");
    parent.watch("never-opened");
    // Let the watch see the victim alive, then kill the other fleet's victim first.
    let quiet = reports_until(&parent, Instant::now() + Duration::from_millis(200)).await;
    assert!(quiet.is_empty(), "nothing died yet, but the watch reported {quiet:?}");
    theirs.kill().unwrap();
    theirs.wait().unwrap();
    let after_theirs = reports_until(&parent, Instant::now() + Duration::from_millis(300)).await;
    assert!(after_theirs.is_empty(), "another fleet's death was reported as ours: {after_theirs:?}");
    ours.kill().unwrap(); // SIGKILL
    ours.wait().unwrap();
    let killed_at = Instant::now();
    let deadline = killed_at + WAIT;
    let mut reported = Vec::new();
    while reported.is_empty() && Instant::now() < deadline {
        reported.extend(reports_until(&parent, Instant::now() + Duration::from_millis(5)).await);
    }
    eprintln!("the watch reported {reported:?} {:?} after the SIGKILL", killed_at.elapsed());
    assert_eq!(reported, vec!["victim".to_owned()]);
    // Reported once, and the live bystander and the endpoint that never existed never.
    let later = reports_until(&parent, Instant::now() + Duration::from_millis(300)).await;
    assert!(later.is_empty(), "{later:?}");
    // A watched endpoint that closes its mailbox is gone too.
    drop(bystander);
    let deadline = Instant::now() + WAIT;
    let mut closed = Vec::new();
    while closed.is_empty() && Instant::now() < deadline {
        closed.extend(reports_until(&parent, Instant::now() + Duration::from_millis(5)).await);
    }
    assert_eq!(closed, vec!["bystander".to_owned()]);
    cleanup_dead_nodes().unwrap();
}

/// Three senders that send as fast as they can, each from its own thread, to one receiver: every
/// message arrives in each sender's order, and each was announced by a wake-up (none had to be
/// found by the receive watchdog). Before `consume_notifications`, iceoryx2's event could be left
/// "notified" with an empty socket, after which no sender's notification woke the receiver and
/// every message came through the watchdog.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_senders_wake_the_receiver_for_every_message() {
    const SENDERS: u32 = 3;
    const PER_SENDER: u32 = 10000;
    let fleet = fleet_name();
    let mut receiver = open(&fleet, "receiver");
    let senders: Vec<_> = (0..SENDERS)
        .map(|k| {
            let sender = open(&fleet, &format!("sender-{k}"));
            std::thread::spawn(move || {
                let deadline = Instant::now() + WAIT;
                for i in 0..PER_SENDER {
                    let payload = [k.to_le_bytes(), i.to_le_bytes()].concat();
                    // A full outbound queue refuses a reliable message: wait for room.
                    while sender.send("receiver", payload.clone()).is_err() {
                        assert!(Instant::now() < deadline, "sender-{k} could not send message {i}");
                        std::thread::sleep(Duration::from_micros(200));
                    }
                    if i % 64 == 0 {
                        std::thread::yield_now();
                    }
                }
                // Keep the mailbox (and its publishers) until the receiver has everything.
                sender
            })
        })
        .collect();
    let mut next = [0u32; SENDERS as usize];
    for _ in 0..SENDERS * PER_SENDER {
        let payload = recv(&mut receiver).await;
        let k = u32::from_le_bytes(payload[0..4].try_into().unwrap()) as usize;
        let i = u32::from_le_bytes(payload[4..8].try_into().unwrap());
        assert_eq!(i, next[k], "sender-{k}'s messages out of order");
        next[k] += 1;
    }
    for sender in senders {
        drop(sender.join().expect("a sender thread panicked"));
    }
    assert_eq!(receiver.found_by_watchdog(), 0, "messages arrived without a wake-up");
}
