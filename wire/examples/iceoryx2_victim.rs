//! A process for `wire/tests/iceoryx2_mailbox.rs` to SIGKILL: it opens the inbox `victim` in the
//! fleet named by its first argument (sized like the test's), tells `parent` it is ready, and
//! then never reads its inbox. It gives up after 60 s in case the test dies first.

use std::time::Duration;

use wire::transport::iceoryx2::{Iceoryx2Mailbox, Iceoryx2Sizing};

fn main() -> std::process::ExitCode {
    let Some(fleet) = std::env::args().nth(1) else {
        eprintln!("usage: iceoryx2_victim FLEET");
        return std::process::ExitCode::FAILURE;
    };
    let sizing = Iceoryx2Sizing { max_processes: 12, max_payload_bytes: 64 * 1024, subscriber_buffer: 12 };
    let victim = match Iceoryx2Mailbox::open(&fleet, "victim", sizing) {
        Ok(mailbox) => mailbox,
        Err(error) => {
            eprintln!("iceoryx2_victim: {error}");
            return std::process::ExitCode::FAILURE;
        }
    };
    if let Err(error) = victim.send("parent", b"ready".to_vec()) {
        eprintln!("iceoryx2_victim: {error}");
        return std::process::ExitCode::FAILURE;
    }
    std::thread::sleep(Duration::from_secs(60));
    std::process::ExitCode::SUCCESS
}
