//! Reproduces the lost wake-up that made an iceoryx2 mailbox stop receiving (see
//! `Iceoryx2Mailbox::consume_notifications` in `wire::transport::iceoryx2`), with raw iceoryx2
//! ports and no code of ours on the path.
//!
//! Three threads notify one event as fast as they can; the main thread waits on the listener's
//! descriptor in tokio's reactor, as the mailbox does, and consumes the notifications on every
//! wake-up, either with one `try_wait` (`once`) or until a pass drains nothing (`until-quiet`,
//! what the mailbox does). A wait that times out although a notification finished after the
//! last consumption is counted as a lost wake-up.
//!
//! ```text
//! cargo run -p wire --example iceoryx2_wake_race -- once 10
//! cargo run -p wire --example iceoryx2_wake_race -- until-quiet 10
//! ```
//! The second argument is the run time in seconds. The event service's name holds the process
//! id; the run leaves nothing behind in /dev/shm.

// The descriptor is handed out by an unsafe accessor of iceoryx2's, and registering a borrowed
// descriptor with tokio is unsafe too; the same contract as the mailbox's `register_wake_fd`.
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

struct BorrowedFd(std::os::fd::RawFd);

impl std::os::fd::AsRawFd for BorrowedFd {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.0
    }
}

/// How long a wait may go without a wake-up before a finished notification counts as lost.
const LOST_AFTER: Duration = Duration::from_millis(200);
const NOTIFIERS: u64 = 3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let until_quiet = match args.next().as_deref() {
        Some("once") => false,
        Some("until-quiet") => true,
        other => return Err(format!("expected `once` or `until-quiet`, got {other:?}").into()),
    };
    let seconds: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10);

    set_log_level(LogLevel::Error);
    let node = NodeBuilder::new().create::<ipc_threadsafe::Service>()?;
    let name = format!("wake-race-{}", std::process::id());
    let event = node.service_builder(&name.as_str().try_into()?).event().max_notifiers(NOTIFIERS as usize).open_or_create()?;
    let listener = event.listener_builder().create()?;

    // Notifications that have returned; read after each consumption.
    let finished = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let mut notifiers = Vec::new();
    for seed in 1..=NOTIFIERS {
        let notifier = event.notifier_builder().create()?;
        let (finished, stop) = (Arc::clone(&finished), Arc::clone(&stop));
        notifiers.push(std::thread::spawn(move || {
            let mut state = seed;
            while !stop.load(Ordering::Relaxed) {
                if notifier.notify().is_err() {
                    break;
                }
                finished.fetch_add(1, Ordering::SeqCst);
                // An irregular pause (and now and then a yield) so the threads interleave
                // differently with the listener each time.
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                for _ in 0..(state >> 54) {
                    std::hint::spin_loop();
                }
                if state % 7 == 0 {
                    std::thread::yield_now();
                }
            }
        }));
    }

    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let (wakes, lost) = runtime.block_on(async {
        // SAFETY: the listener outlives `readiness`, and nothing closes the descriptor.
        let fd = BorrowedFd(unsafe { listener.file_descriptor().native_handle() });
        // SAFETY: as above.
        let readiness = unsafe { tokio::io::unix::AsyncFd::register_with_interest(fd, tokio::io::Interest::READABLE) }?;
        let consume = || -> Result<(), Box<dyn std::error::Error>> {
            while listener.try_wait(|_| {})? > 0 && until_quiet {}
            Ok(())
        };
        let (mut wakes, mut lost) = (0u64, 0u64);
        let mut finished_at_consumption = finished.load(Ordering::SeqCst);
        let end = Instant::now() + Duration::from_secs(seconds);
        while Instant::now() < end {
            match tokio::time::timeout(LOST_AFTER, readiness.readable()).await {
                Ok(guard) => {
                    let mut guard = guard?;
                    wakes += 1;
                    consume()?;
                    guard.clear_ready();
                }
                Err(_elapsed) => {
                    if finished.load(Ordering::SeqCst) > finished_at_consumption {
                        lost += 1;
                    }
                    consume()?;
                }
            }
            finished_at_consumption = finished.load(Ordering::SeqCst);
        }
        Ok::<_, Box<dyn std::error::Error>>((wakes, lost))
    })?;
    stop.store(true, Ordering::Relaxed);
    for notifier in notifiers {
        let _ = notifier.join();
    }
    println!(
        "{} notifications, {wakes} wake-ups, {lost} lost wake-ups ({})",
        finished.load(Ordering::SeqCst),
        if until_quiet { "until-quiet" } else { "once" }
    );
    Ok(())
}
