//! What a finished fleet may have left behind: processes it started that are still this
//! process's children, and iceoryx2 files of its own.
//!
//! # Which iceoryx2 files are a fleet's
//!
//! Other fleets run on this machine at the same time, so only a fleet's own files may be
//! counted. iceoryx2 0.10 does not put the service name into its `/dev/shm` names: every file
//! there is `iox2_<hash>_<ids>.<suffix>` (`.data`, `.connection`, `.dynamic`, `.event_mgmt`,
//! ...), where the hash names the *kind* of storage (the same in every fleet) and the ids are
//! decimal `UniqueSystemId`s (a `u128`: seconds, nanoseconds, **pid**, counter, low to high 32
//! bits) of the port, listener or service the file belongs to, created by the process with that
//! pid. The node files under `/tmp/iceoryx2/nodes` are named by node ids of the same form. So:
//!
//! * a file is the fleet's if an id in its name carries the pid of one of the fleet's processes
//!   (its supervisor and every process it started) and it was not there before the fleet
//!   started (a pid reused from a process of an earlier fleet);
//! * a service's static config, `/tmp/iceoryx2/services/iox2_<hash of the name>.service`, is the
//!   fleet's if it says `service_name = "<fleet>/...`.
//!
//! Nothing here deletes a file. iceoryx2's dead-node cleanup is machine-wide: a process of any
//! fleet that opens a mailbox removes this fleet's dead nodes too, so a leak can go unseen while
//! another fleet starts, but a file reported is always this fleet's.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Every iceoryx2 file on the machine: `/dev/shm/iox2_*` and everything under `/tmp/iceoryx2`.
pub fn iceoryx2_files() -> BTreeSet<PathBuf> {
    let mut files = BTreeSet::new();
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with("iox2_") {
                files.insert(entry.path());
            }
        }
    }
    let mut dirs = vec![PathBuf::from("/tmp/iceoryx2")];
    while let Some(dir) = dirs.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries.flatten() {
            match entry.file_type() {
                Ok(kind) if kind.is_dir() => dirs.push(entry.path()),
                Ok(_) => {
                    files.insert(entry.path());
                }
                Err(_) => {}
            }
        }
    }
    files
}

/// The pids carried by the iceoryx2 ids in a path: every run of 20 or more decimal digits (a
/// `u128` id; the hex hashes are cut at their letters, and the ids of this machine's pids and
/// clock are far above 10^19) whose bits 64..96 hold the pid.
pub fn pids_in(path: &Path) -> Vec<u32> {
    let text = path.to_string_lossy();
    text.split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|part| part.len() >= 20 && part.bytes().all(|b| b.is_ascii_digit()))
        .filter_map(|part| part.parse::<u128>().ok())
        .map(|id| (id >> 64) as u32)
        .collect()
}

/// A fleet's identity, for the attribution rule of the module docs.
#[derive(Debug, Clone, Default)]
pub struct FleetFiles {
    /// iceoryx2 files that existed before the fleet started.
    pub before: BTreeSet<PathBuf>,
    /// The supervisor's and every started process's pid.
    pub pids: BTreeSet<u32>,
    /// The fleet's name (its services are `<fleet>/...`); none over TCP.
    pub fleet: Option<String>,
}

impl FleetFiles {
    /// The fleet's iceoryx2 files now.
    pub fn now(&self) -> Vec<PathBuf> {
        iceoryx2_files().into_iter().filter(|path| !self.before.contains(path) && self.is_ours(path)).collect()
    }

    /// Whether `path` is the fleet's by the rule of the module docs.
    pub fn is_ours(&self, path: &Path) -> bool {
        if pids_in(path).iter().any(|pid| self.pids.contains(pid)) {
            return true;
        }
        let Some(fleet) = &self.fleet else { return false };
        path.extension().is_some_and(|e| e == "service")
            && std::fs::read_to_string(path).is_ok_and(|text| text.contains(&format!("service_name = \"{fleet}/")))
    }

    /// The fleet's files still there after waiting up to `patience` for them to go (the
    /// dead-node cleanup runs after the processes are reaped).
    pub fn left_after(&self, patience: Duration) -> Vec<PathBuf> {
        let deadline = Instant::now() + patience;
        loop {
            let left = self.now();
            if left.is_empty() || Instant::now() >= deadline {
                return left;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// The parent of process `pid`, from `/proc/PID/stat` (none if there is no such process).
fn parent_of(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // `pid (comm) state ppid ...`: the name may hold spaces and parentheses; the last `)` ends it.
    let after = &stat[stat.rfind(')')? + 1..];
    after.split_whitespace().nth(1)?.parse().ok()
}

/// Those of `pids` that are still children of this process (running, stopped or unreaped),
/// after waiting up to `patience` for them to go. A pid that now belongs to a process of
/// someone else (reused) is not counted.
pub fn children_left(pids: &[u32], patience: Duration) -> Vec<u32> {
    let me = std::process::id();
    let deadline = Instant::now() + patience;
    loop {
        let left: Vec<u32> = pids.iter().copied().filter(|pid| parent_of(*pid) == Some(me)).collect();
        if left.is_empty() || Instant::now() >= deadline {
            return left;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn ids_give_their_pids_and_hashes_give_none() {
        let pid = 4_242u32;
        let id: u128 = (u128::from(pid) << 64) | (7u128 << 96) | 12_345;
        let path = PathBuf::from(format!("/dev/shm/iox2_3f2a9b_{id}.data"));
        assert_eq!(pids_in(&path), vec![pid]);
        assert!(pids_in(Path::new("/dev/shm/iox2_3f2a9b4c.dynamic")).is_empty());
        let files = FleetFiles { pids: [pid].into(), ..FleetFiles::default() };
        assert!(files.is_ours(&path));
        assert!(!FleetFiles::default().is_ours(&path));
    }

    #[test]
    fn a_child_is_left_until_it_is_reaped() {
        let mut child = std::process::Command::new("sleep").arg("5").spawn().unwrap();
        let pid = child.id();
        assert_eq!(children_left(&[pid], Duration::ZERO), vec![pid]);
        child.kill().unwrap();
        // Killed but not reaped: a zombie is still ours.
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(children_left(&[pid], Duration::ZERO), vec![pid]);
        child.wait().unwrap();
        assert!(children_left(&[pid], Duration::ZERO).is_empty());
    }
}
