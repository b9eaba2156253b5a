//! TCP connections authenticated with a fleet secret (wire/src/transport/auth.rs), through the
//! public `Mailbox` API on loopback: processes that share the key talk; a stranger (no key, the
//! wrong key, a raw socket writing well-formed frames) delivers nothing. Every wait is bounded;
//! no assertion is about time.

// Test helpers: a failed setup should stop the test loudly.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::time::timeout;
use wire::messages::world_to_orchestrator;
use wire::transport::auth::FleetKey;
use wire::transport::{Directory, Mailbox};
use wire::{Endpoint, Message};

fn free_port() -> SocketAddr {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap()
}

fn numbered(n: u32) -> Message {
    Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { pid: n })
}

fn directory(addresses: &BTreeMap<Endpoint, SocketAddr>, key: Option<&[u8]>) -> Directory {
    Directory::Tcp { addresses: addresses.clone(), bind: None, key: key.map(|k| Arc::new(FleetKey::from_bytes(k).unwrap())) }
}

const KEY: &[u8] = b"a fleet secret of more than sixteen bytes";
/// The endpoint the peer with the wrong key claims.
const WRONG: Endpoint = Endpoint::Robot(coord::coverage::Rank(0));

/// The numbers that reach `mailbox` within `wait`.
async fn received(mailbox: &mut Mailbox, wait: Duration) -> Vec<u32> {
    let mut numbers = Vec::new();
    while let Ok(Some(Ok(envelope))) = timeout(wait, mailbox.recv()).await {
        match envelope.message {
            Message::WorldToOrchestrator(world_to_orchestrator::Message::Ready { pid }) => numbers.push(pid),
            other => panic!("unexpected {other:?}"),
        }
    }
    numbers
}

#[tokio::test(flavor = "current_thread")]
async fn peers_with_the_key_talk_and_strangers_deliver_nothing() {
    let addresses: BTreeMap<Endpoint, SocketAddr> =
        [(Endpoint::World, free_port()), (Endpoint::Orchestrator, free_port()), (Endpoint::Planner, free_port()), (WRONG, free_port())]
            .into_iter()
            .collect();
    let mut orchestrator = Mailbox::open(Endpoint::Orchestrator, &directory(&addresses, Some(KEY))).await.unwrap();
    let world = Mailbox::open(Endpoint::World, &directory(&addresses, Some(KEY))).await.unwrap();
    // A process without the key, and one with another key, both claiming to be fleet members.
    let stranger = Mailbox::open(Endpoint::Planner, &directory(&addresses, None)).await.unwrap();
    for n in 0..50 {
        world.send(Endpoint::Orchestrator, &numbered(n)).unwrap();
    }
    for n in 1000..1010 {
        let _ = stranger.send(Endpoint::Orchestrator, &numbered(n));
    }
    assert_eq!(received(&mut orchestrator, Duration::from_secs(3)).await, (0..50).collect::<Vec<_>>());
    let wrong = Mailbox::open(WRONG, &directory(&addresses, Some(b"another secret, also long enough"))).await.unwrap();
    for n in 2000..2010 {
        let _ = wrong.send(Endpoint::Orchestrator, &numbered(n));
    }
    // A raw socket that writes well-formed, length-prefixed frames without any handshake.
    let mut raw = tokio::net::TcpStream::connect(addresses[&Endpoint::Orchestrator]).await.unwrap();
    for n in 3000..3010 {
        let frame = wire::frame::encode(Endpoint::World, &numbered(n)).unwrap();
        let mut bytes = (frame.len() as u32).to_le_bytes().to_vec();
        bytes.extend_from_slice(&frame);
        if raw.write_all(&bytes).await.is_err() {
            break;
        }
    }
    // The legitimate peer still gets through after the strangers.
    world.send(Endpoint::Orchestrator, &numbered(99)).unwrap();
    assert_eq!(received(&mut orchestrator, Duration::from_secs(3)).await, vec![99]);
    drop((stranger, wrong));
}

#[tokio::test(flavor = "current_thread")]
async fn a_keyed_sender_does_not_deliver_to_a_listener_without_the_key() {
    // A misconfigured fleet (one process without the key) fails closed: nothing is delivered,
    // and the sender marks the peer down instead of sending in the clear.
    let addresses: BTreeMap<Endpoint, SocketAddr> =
        [(Endpoint::World, free_port()), (Endpoint::Orchestrator, free_port())].into_iter().collect();
    let mut open_listener = Mailbox::open(Endpoint::Orchestrator, &directory(&addresses, None)).await.unwrap();
    let keyed = Mailbox::open(Endpoint::World, &directory(&addresses, Some(KEY))).await.unwrap();
    keyed.send(Endpoint::Orchestrator, &numbered(1)).unwrap();
    assert!(received(&mut open_listener, Duration::from_secs(3)).await.is_empty());
}
