//! Removing what reaped processes left in iceoryx2, including what iceoryx2's own dead-node
//! cleanup never removes.
//!
//! # Why iceoryx2's cleanup is not enough
//!
//! iceoryx2 0.10 writes every file of a node (its details, each service tag and port tag) in two
//! steps: it creates the file with mode `0600`, writes it, and then makes it read-only (`0400`).
//! Its listings skip a file still in mode `0600` as "being created". A process SIGKILLed between
//! the two steps, which happens while it is starting up (a restarted robot fenced ~130 ms after
//! its start is one), leaves such a file behind, and then:
//!
//! * an unfinished **tag** (the node was created, it was opening a service or a port): the node
//!   is listed as dead, but its cleanup, which removes the tags it lists and then the node's
//!   details file and directory, finds the directory not empty, gives up and leaves the node's
//!   directory (with the unfinished tag) and its monitor files. Every later cleanup, by any
//!   process, finds the same and gives up the same way: the files stay for good.
//! * an unfinished **node** (killed while the node itself was being created, before its monitor
//!   existed or was finished): iceoryx2 does not list it at all, so its directory and details file
//!   stay for good.
//!
//! * an unfinished **service** (killed while creating a service, after its service tag): its
//!   static config (`/tmp/iceoryx2/services/iox2_<hash>.service`) stays in mode `0600`, and
//!   anyone opening the service later waits for a creation that never ends.
//! * a **half-made dynamic config** (killed between creating a service's shared-memory dynamic
//!   config, `/dev/shm/iox2_<hash>_<id>.dynamic`, and giving it its size): the file stays empty,
//!   and iceoryx2's dead-node cleanup, which opens the dynamic config of every service a dead
//!   node's tags name, waits for its size to be set without any time limit (0.10's
//!   `posix_shared_memory` open retries an empty segment every millisecond, whatever its
//!   timeout): the cleanup, and the process calling it, hang for good.
//! * an **orphan listener event** (`/dev/shm/iox2_<hash>_<id>.event_mgmt`, a listener's
//!   event segment, `<id>` the listener port's): left by a process killed while creating its
//!   listener, before the port was recorded anywhere iceoryx2's cleanup looks, so no cleanup
//!   removes it.
//!
//! An unfinished file guards nothing: iceoryx2 creates a tag before the resource it stands for,
//! and a node's ports and services only once the node exists. So a supervisor that knows a
//! process is dead may remove the unfinished files of that process's nodes, after which
//! iceoryx2's cleanup removes the rest as usual.
//!
//! # Which nodes are a reaped process's
//!
//! A node's id (its directory and monitor file names) is a `UniqueSystemId`: from the low to the
//! high 32 bits, the seconds and nanoseconds of its creation on the monotonic clock, the pid of
//! the process that created it, and a counter. A node whose id carries the pid of a process this
//! supervisor started and has reaped, and was created between the start and the reaping, is that
//! process's: the pid was that process's all that time. A node of an earlier process with the
//! same pid was created before the start, and one of a later process (the pid reused) after
//! the reaping. Nothing here touches a node that iceoryx2 lists as alive.
//!
//! The shared-memory files in `/dev/shm` carry the same kind of id, of the port or service
//! the file belongs to, made by the process that created it. Of those, only the two above are
//! removed by hand: an empty dynamic config before any cleanup opens it (its creator dead: a
//! reaped process, or for [`remove_half_made_dynamic_configs`] any pid with no live process),
//! and a listener event of a reaped process or of a pid with no live process, once iceoryx2's
//! cleanup has removed what it knows ([`remove_orphan_listener_events`]). A
//! finished dynamic config outlives its creator (the service is everyone's who opened it: a
//! restarted robot reopens its old inbox's), so it is never removed here.
//!
//! A service has no creator in its name, and another process may be creating it right now, so
//! unfinished services are removed only by [`cleanup_after_fleet`], once every process of a
//! fleet is reaped: a service is the fleet's if its name starts with `<fleet>/` (every service
//! of a fleet's mailboxes is so named), or, when it was left before its name was written, if a
//! service tag of one of the fleet's dead nodes names its hash.

use std::collections::{BTreeMap, BTreeSet};
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use ::iceoryx2::config::Config;
use ::iceoryx2::node::{Node, NodeState, NodeView as _};
use ::iceoryx2::prelude::CallbackProgression;
use iceoryx2_bb_posix::clock::{ClockType, Time};

use super::{cleanup_dead_nodes, init_iceoryx2_logging, Iceoryx2Error, Svc};

/// The mode iceoryx2 gives a node's file while writing it (its listings skip such files).
const BEING_CREATED_MODE: u32 = 0o600;
/// How long to wait for another process that is cleaning up one of the nodes at the same time.
const CLEANER_PATIENCE: Duration = Duration::from_secs(2);

/// A process this supervisor started and has reaped (`waitpid` returned for it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReapedProcess {
    /// Its pid.
    pub pid: u32,
    /// Taken before it was started.
    pub started: Instant,
    /// Taken after it was reaped.
    pub reaped: Instant,
}

/// What [`cleanup_after`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cleaned {
    /// Nodes of the reaped processes found.
    pub nodes: usize,
    /// Unfinished files of theirs removed (see the module docs).
    pub unfinished_files: usize,
    /// Their nodes still there afterwards (another process is still cleaning one up, or a
    /// file could not be removed; logged).
    pub left: usize,
    /// Unfinished service static configs removed ([`cleanup_after_fleet`] only).
    pub unfinished_services: usize,
    /// Empty dynamic configs of services removed (see the module docs).
    pub half_made_dynamic_configs: usize,
    /// Listener events of the reaped processes that no cleanup knew, removed.
    pub orphan_listener_events: usize,
}

/// [`cleanup_after`] for a whole fleet whose every process (`processes`) is reaped: also removes
/// the fleet's unfinished services (see the module docs).
pub fn cleanup_after_fleet(fleet: &str, processes: &[ReapedProcess]) -> Result<Cleaned, Iceoryx2Error> {
    init_iceoryx2_logging();
    let config = Config::global_config();
    let layout = Layout::of(config);
    let hashes: BTreeSet<String> = layout.nodes_of(processes).into_iter().flat_map(|id| layout.service_tags(id)).collect();
    let mut cleaned = cleanup_after(processes)?;
    cleaned.unfinished_services = layout.remove_unfinished_services(fleet, &hashes);
    Ok(cleaned)
}

/// Removes every iceoryx2 node of the reaped `processes`, also those iceoryx2's cleanup would
/// leave for good (see the module docs), and then cleans up every other dead node as
/// [`cleanup_dead_nodes`] does.
pub fn cleanup_after(processes: &[ReapedProcess]) -> Result<Cleaned, Iceoryx2Error> {
    init_iceoryx2_logging();
    let config = Config::global_config();
    let layout = Layout::of(config);
    let ours = layout.nodes_of(processes);
    let mut cleaned = Cleaned {
        nodes: ours.len(),
        // Before anything opens a dynamic config (iceoryx2's cleanup below would hang on an
        // empty one).
        half_made_dynamic_configs: layout.remove_half_made_dynamic_configs(|id| layout.made_by(id, processes) || creator_is_gone(id)),
        ..Cleaned::default()
    };
    if !ours.is_empty() {
        let listed = listed_states(config, &ours)?;
        for id in &ours {
            cleaned.unfinished_files += match listed.get(id) {
                Some(Listed::Alive) => {
                    tracing::warn!(id, "iceoryx2: a node of a reaped process is listed alive; left alone");
                    0
                }
                Some(Listed::Dead) => layout.remove_unfinished_tags(*id),
                None => layout.remove_unfinished_node(*id),
            };
        }
        Node::<Svc>::list(config, |state| {
            if let NodeState::Dead(view) = state {
                if ours.contains(&view.id().value()) {
                    if let Err(error) = view.blocking_remove_stale_resources(CLEANER_PATIENCE) {
                        tracing::warn!(?error, "iceoryx2: could not remove the stale resources of a reaped process's node");
                    }
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| Iceoryx2Error::Cleanup { reason: format!("{e:?}") })?;
        cleaned.left = ours.iter().filter(|id| layout.exists(**id)).count();
        if cleaned.left > 0 {
            tracing::warn!(left = cleaned.left, "iceoryx2: nodes of reaped processes are still there after their cleanup");
        }
    }
    cleanup_dead_nodes()?;
    cleaned.orphan_listener_events = layout.remove_listener_events_of(processes);
    Ok(cleaned)
}

/// Removes the empty dynamic configs of services whose creator no longer runs (see the module
/// docs), which iceoryx2's dead-node cleanup would wait on for ever; returns how many.
/// [`cleanup_dead_nodes`] calls it first.
pub fn remove_half_made_dynamic_configs() -> usize {
    let layout = Layout::of(Config::global_config());
    layout.remove_half_made_dynamic_configs(creator_is_gone)
}

/// Removes the listener events made by a process that no longer runs (see the module docs),
/// which no cleanup of iceoryx2's knows when the process died before its port was recorded;
/// returns how many. Only after iceoryx2's own cleanup, which removes those it knows:
/// [`cleanup_dead_nodes`] calls it last.
pub fn remove_orphan_listener_events() -> usize {
    let layout = Layout::of(Config::global_config());
    let orphans = layout.segments(&layout.listener_event_suffix, |id, _| creator_is_gone(id));
    orphans.iter().filter(|path| remove(path)).count()
}

/// Whether no live process has the pid in `id` (see the module docs). A process that died but
/// was not reaped yet (a zombie) runs no more; a pid taken again by a later process counts as
/// alive (the creator is then left to [`cleanup_after`], whose supervisor knows it reaped it).
fn creator_is_gone(id: u128) -> bool {
    match std::fs::read_to_string(format!("/proc/{}/stat", pid_of(id))) {
        // The state is the first field after the command, which is in parentheses and may hold
        // anything.
        Ok(stat) => stat.rsplit_once(')').is_some_and(|(_, rest)| rest.trim_start().starts_with(['Z', 'X'])),
        Err(error) => error.kind() == std::io::ErrorKind::NotFound,
    }
}

/// How iceoryx2 lists a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Listed {
    Alive,
    Dead,
}

/// iceoryx2's state of each of `ids` it lists.
fn listed_states(config: &Config, ids: &BTreeSet<u128>) -> Result<BTreeMap<u128, Listed>, Iceoryx2Error> {
    let mut states = BTreeMap::new();
    Node::<Svc>::list(config, |state| {
        let (id, listed) = match &state {
            NodeState::Alive(view) => (view.id().value(), Listed::Alive),
            NodeState::Dead(view) => (view.id().value(), Listed::Dead),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => return CallbackProgression::Continue,
        };
        if ids.contains(&id) {
            states.insert(id, listed);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| Iceoryx2Error::Cleanup { reason: format!("{e:?}") })?;
    Ok(states)
}

/// The pid in a node id (see the module docs).
fn pid_of(id: u128) -> u32 {
    (id >> 64) as u32
}

/// When a node id was made, on the monotonic clock (see the module docs).
fn made_at(id: u128) -> Duration {
    Duration::new(u64::from(id as u32), (id >> 32) as u32)
}

/// Where iceoryx2 keeps its nodes' files, from its configuration.
#[derive(Debug)]
struct Layout {
    /// The directory of every node's directory and monitor files.
    nodes: PathBuf,
    /// The prefix of every file name (`iox2_`).
    prefix: String,
    /// The suffix of a node's monitor file (`.node_monitor`).
    monitor_suffix: String,
    /// The suffix of a node's details file (`.details`).
    details_suffix: String,
    /// The suffixes of a node's tags (`.port_tag`, `.service_tag`).
    tag_suffixes: [String; 2],
    /// The directory of the services' static configs.
    services: PathBuf,
    /// The suffix of a service's static config (`.service`).
    service_suffix: String,
    /// Where the shared-memory segments are (`/dev/shm`, POSIX shared memory on Linux).
    shm: PathBuf,
    /// The suffix of a service's dynamic config (`.dynamic`).
    dynamic_suffix: String,
    /// The suffix of a listener's event segment (`.event_mgmt`: iceoryx2-cal appends `_mgmt` to
    /// the event suffix).
    listener_event_suffix: String,
}

impl Layout {
    fn of(config: &Config) -> Layout {
        let node = &config.global.node;
        Layout {
            nodes: PathBuf::from(config.global.node_dir().to_string()),
            prefix: config.global.prefix.to_string(),
            monitor_suffix: node.monitor_suffix.to_string(),
            details_suffix: node.static_config_suffix.to_string(),
            tag_suffixes: [node.port_tag_suffix.to_string(), node.service_tag_suffix.to_string()],
            services: PathBuf::from(config.global.service_dir().to_string()),
            service_suffix: config.global.service.static_config_storage_suffix.to_string(),
            shm: PathBuf::from("/dev/shm"),
            dynamic_suffix: config.global.service.dynamic_config_storage_suffix.to_string(),
            listener_event_suffix: format!("{}_mgmt", config.global.service.event_connection_suffix),
        }
    }

    /// The id in a shared-memory segment's name, `iox2_<hash>_<id><suffix>`.
    fn shm_id(&self, name: &str, suffix: &str) -> Option<u128> {
        let (_hash, id) = name.strip_prefix(&self.prefix)?.strip_suffix(suffix)?.split_once('_')?;
        if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        id.parse().ok()
    }

    /// The shared-memory segments with `suffix` and an id for which `pick` holds.
    fn segments(&self, suffix: &str, mut pick: impl FnMut(u128, &std::fs::Metadata) -> bool) -> Vec<PathBuf> {
        let Ok(entries) = std::fs::read_dir(&self.shm) else { return Vec::new() };
        entries
            .flatten()
            .filter(|entry| {
                let name = entry.file_name().to_string_lossy().into_owned();
                let Some(id) = self.shm_id(&name, suffix) else { return false };
                entry.metadata().is_ok_and(|meta| meta.is_file() && pick(id, &meta))
            })
            .map(|entry| entry.path())
            .collect()
    }

    /// Removes the empty dynamic configs made by a creator for which `gone` holds; returns how
    /// many.
    fn remove_half_made_dynamic_configs(&self, gone: impl Fn(u128) -> bool) -> usize {
        let half_made = self.segments(&self.dynamic_suffix, |id, meta| meta.len() == 0 && gone(id));
        half_made.iter().filter(|path| remove(path)).count()
    }

    /// Removes the listener events made by the reaped `processes` that are still there (once
    /// iceoryx2's cleanup has run, no port of theirs is left to use one); returns how many.
    fn remove_listener_events_of(&self, processes: &[ReapedProcess]) -> usize {
        let events = self.segments(&self.listener_event_suffix, |id, _| self.made_by(id, processes));
        events.iter().filter(|path| remove(path)).count()
    }

    /// The service hashes named by node `id`'s service tags (`iox2_<hash>.service_tag`).
    fn service_tags(&self, id: u128) -> Vec<String> {
        let Ok(entries) = std::fs::read_dir(self.directory(id)) else { return Vec::new() };
        let suffix = &self.tag_suffixes[1];
        entries
            .flatten()
            .filter_map(|entry| {
                let name = entry.file_name().to_string_lossy().into_owned();
                Some(name.strip_prefix(&self.prefix)?.strip_suffix(suffix.as_str())?.to_owned())
            })
            .collect()
    }

    /// Removes the unfinished static configs of services of `fleet` or with one of `hashes`;
    /// returns how many. Only for a fleet whose processes are all gone (see the module docs).
    fn remove_unfinished_services(&self, fleet: &str, hashes: &BTreeSet<String>) -> usize {
        let Ok(entries) = std::fs::read_dir(&self.services) else { return 0 };
        let named = format!("service_name = \"{fleet}/");
        entries
            .flatten()
            .filter(|entry| {
                let name = entry.file_name().to_string_lossy().into_owned();
                let Some(hash) = name.strip_prefix(&self.prefix).and_then(|rest| rest.strip_suffix(self.service_suffix.as_str())) else {
                    return false;
                };
                is_unfinished(&entry.path())
                    && (hashes.contains(hash) || std::fs::read_to_string(entry.path()).is_ok_and(|text| text.contains(&named)))
            })
            .filter(|entry| remove(&entry.path()))
            .count()
    }

    /// The node id a name in the node directory stands for: a node's directory (`ID`) or one of
    /// its monitor files (`iox2_ID.node_monitor`, `..._context`, `..._owner_lock`).
    fn id_in(&self, name: &str) -> Option<u128> {
        let digits = match name.strip_prefix(&self.prefix) {
            Some(rest) => rest.split_once(&self.monitor_suffix)?.0,
            None => name,
        };
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        digits.parse().ok()
    }

    /// The ids of the nodes of `processes` on this machine (see the module docs).
    fn nodes_of(&self, processes: &[ReapedProcess]) -> BTreeSet<u128> {
        let Ok(entries) = std::fs::read_dir(&self.nodes) else { return BTreeSet::new() };
        let ids: BTreeSet<u128> = entries.flatten().filter_map(|entry| self.id_in(&entry.file_name().to_string_lossy())).collect();
        ids.into_iter().filter(|id| self.made_by(*id, processes)).collect()
    }

    /// Whether the iceoryx2 id `id` was made by one of the reaped `processes`: it carries the
    /// pid of one and was made while that one lived (see the module docs).
    fn made_by(&self, id: u128, processes: &[ReapedProcess]) -> bool {
        // The monotonic clock's now, then `Instant::now`: the id's creation is placed at most
        // the gap between the two later than it was, never earlier.
        let Ok(monotonic_now) = Time::now_with_clock(ClockType::Monotonic).map(|now| now.as_duration()) else {
            tracing::warn!("iceoryx2: the monotonic clock could not be read; the files of reaped processes are left to iceoryx2");
            return false;
        };
        let now = Instant::now();
        let Some(made) = now.checked_sub(monotonic_now.saturating_sub(made_at(id))) else { return false };
        processes.iter().any(|p| p.pid == pid_of(id) && p.started <= made && made <= p.reaped)
    }

    fn directory(&self, id: u128) -> PathBuf {
        self.nodes.join(id.to_string())
    }

    fn monitor_files(&self, id: u128) -> [PathBuf; 3] {
        let monitor = format!("{}{id}{}", self.prefix, self.monitor_suffix);
        [self.nodes.join(&monitor), self.nodes.join(format!("{monitor}_context")), self.nodes.join(format!("{monitor}_owner_lock"))]
    }

    fn exists(&self, id: u128) -> bool {
        self.directory(id).exists() || self.monitor_files(id).iter().any(|path| path.exists())
    }

    /// Removes the tags of dead node `id` that iceoryx2 never finished writing; returns how
    /// many.
    fn remove_unfinished_tags(&self, id: u128) -> usize {
        let Ok(entries) = std::fs::read_dir(self.directory(id)) else { return 0 };
        entries
            .flatten()
            .filter(|entry| {
                let name = entry.file_name().to_string_lossy().into_owned();
                name.starts_with(&self.prefix)
                    && self.tag_suffixes.iter().any(|suffix| name.ends_with(suffix.as_str()))
                    && is_unfinished(&entry.path())
            })
            .filter(|entry| remove(&entry.path()))
            .count()
    }

    /// Removes the files of node `id`, which iceoryx2 does not list (it died while its node was
    /// being created, so the node holds no port or service): its details file, its monitor files
    /// and its directory. Returns how many files.
    fn remove_unfinished_node(&self, id: u128) -> usize {
        let directory = self.directory(id);
        let mut removed = 0;
        if let Ok(entries) = std::fs::read_dir(&directory) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if name.starts_with(&self.prefix) && name.ends_with(&self.details_suffix) && remove(&entry.path()) {
                    removed += 1;
                }
            }
            if let Err(error) = std::fs::remove_dir(&directory) {
                tracing::warn!(%error, directory = %directory.display(), "iceoryx2: could not remove an unfinished node's directory");
            }
        }
        for path in self.monitor_files(id) {
            if path.exists() && remove(&path) {
                removed += 1;
            }
        }
        removed
    }
}

/// Whether iceoryx2 never finished writing the file at `path` (see the module docs).
fn is_unfinished(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|meta| meta.is_file() && meta.permissions().mode() & 0o777 == BEING_CREATED_MODE)
}

/// Removes a file; a file already gone (another process's cleanup) is not an error.
fn remove(path: &Path) -> bool {
    match std::fs::remove_file(path) {
        Ok(()) => true,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => false,
        Err(error) => {
            tracing::warn!(%error, path = %path.display(), "iceoryx2: could not remove a file of a reaped process's node");
            false
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// The decoding of ids above agrees with iceoryx2's own accessors, for a node of this process.
    #[test]
    fn a_node_id_carries_its_pid_and_its_creation_on_the_monotonic_clock() {
        super::super::init_iceoryx2_logging();
        let before = Time::now_with_clock(ClockType::Monotonic).unwrap().as_duration();
        let node = super::super::create_node("reaped-unit-test").unwrap();
        let after = Time::now_with_clock(ClockType::Monotonic).unwrap().as_duration();
        let id = node.id();
        assert_eq!(pid_of(id.value()), std::process::id());
        assert_eq!(id.pid::<Svc>().unwrap().value() as u32, std::process::id());
        let made = made_at(id.value());
        assert_eq!(made, id.creation_time::<Svc>().unwrap().as_duration());
        assert!(before <= made && made <= after, "{before:?} <= {made:?} <= {after:?}");
    }

    #[test]
    fn names_in_the_node_directory_give_their_node_ids() {
        let layout = Layout::of(Config::global_config());
        let id: u128 = 1_633_684_711_058_151_475_296_068_477_968_869;
        assert_eq!(layout.id_in(&id.to_string()), Some(id));
        for suffix in ["", "_context", "_owner_lock"] {
            assert_eq!(layout.id_in(&format!("iox2_{id}.node_monitor{suffix}")), Some(id));
        }
        assert_eq!(layout.id_in("iox2_node.details"), None);
        assert_eq!(layout.id_in("iox2_.node_monitor"), None);
        assert_eq!(layout.id_in("lost+found"), None);
    }

    /// A process started and reaped in the past holds no node of this process: only nodes made
    /// while a reaped process lived are its.
    #[test]
    fn only_nodes_made_during_a_reaped_process_life_are_its() {
        let layout = Layout::of(Config::global_config());
        let node = super::super::create_node("reaped-window-test").unwrap();
        let id = node.id().value();
        let now = Instant::now();
        let me = std::process::id();
        let during = ReapedProcess { pid: me, started: now - Duration::from_secs(5), reaped: now + Duration::from_secs(5) };
        assert!(layout.nodes_of(&[during]).contains(&id));
        let earlier = ReapedProcess { pid: me, started: now - Duration::from_secs(5), reaped: now - Duration::from_secs(4) };
        assert!(!layout.nodes_of(&[earlier]).contains(&id));
        let other = ReapedProcess { pid: me.wrapping_add(1), ..during };
        assert!(!layout.nodes_of(&[other]).contains(&id));
    }
}
