//! The files a run writes beside `metrics.json` for people and other tools, one module per
//! artefact: the coverage pictures ([`coverage`]), `timeline.csv` ([`timeline`]), the formation
//! picture ([`formation`]), `orchestrator verify` ([`verify`]) and `orchestrator export --mcap`
//! ([`export`]).
//!
//! [`RunArtefacts`] is the one fold both coverage hosts feed every trace record into, as the
//! record is made and whatever `--trace` keeps in `trace.jsonl` (the live host from its trace
//! sink, the simulated host from its recorder): so the pictures and the timeline of a live run
//! and of a simulated one come from the same code and the same records, and they are written
//! at every trace level, `--trace none` included.

pub mod coverage;
pub mod export;
pub mod formation;
pub mod timeline;
pub mod verify;

use std::path::Path;

use anyhow::Context;
use coord::trace::TraceRecord;
use world::Terrain;

use crate::config::Resolved;
use coverage::CoverageCanvas;
use timeline::Timeline;

/// The pictures and timeline of a coverage run, folded record by record.
#[derive(Debug, Clone)]
pub struct RunArtefacts {
    canvas: CoverageCanvas,
    timeline: Timeline,
    title: String,
}

impl RunArtefacts {
    /// The fold for `resolved` on `terrain` (the map the run covers), before the first record.
    pub fn new(resolved: &Resolved, terrain: &Terrain) -> RunArtefacts {
        let size = terrain.size();
        let starts = resolved.start_cells();
        let free: Vec<bool> = (0..size.cell_count()).map(|i| terrain.is_free(size.cell_at(i))).collect();
        // The world's rule (world::World::new): the free cells in the components of the starts.
        let mut reachable = vec![false; size.cell_count()];
        for start in &starts {
            if terrain.is_free(*start) && !reachable[size.index(*start)] {
                for (slot, member) in reachable.iter_mut().zip(terrain.component_of(*start)) {
                    *slot |= member;
                }
            }
        }
        let free_cells = reachable.iter().filter(|r| **r).count() as u64;
        let distinct_starts = starts.iter().collect::<std::collections::BTreeSet<_>>().len() as u64;
        let fast = resolved.algorithm == coord::coverage::node::Algorithm::Fast;
        RunArtefacts {
            canvas: CoverageCanvas::new(size, &free, &reachable, &starts),
            timeline: Timeline::new(free_cells, distinct_starts, u64::from(resolved.robots), fast),
            title: format!("{} on {} with {} robots, seed {}", resolved.algorithm, resolved.map, resolved.robots, resolved.seed),
        }
    }

    /// Takes the next record of the run.
    pub fn observe(&mut self, record: &TraceRecord) {
        self.canvas.observe(record);
        self.timeline.observe(record);
    }

    /// Writes `coverage.svg`, `coverage.png`, `coverage-L.svg` and `coverage-L.png` for each
    /// level L of [`coverage::SNAPSHOT_LEVELS`] the run reached, and `timeline.csv` into `out`.
    pub fn write(&self, out: &Path) -> anyhow::Result<()> {
        let write = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
            let path = out.join(name);
            std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))
        };
        // A snapshot of an earlier run into the same directory must not stay beside this one's.
        for level in coverage::SNAPSHOT_LEVELS {
            for extension in ["svg", "png"] {
                let path = out.join(format!("coverage-{level}.{extension}"));
                match std::fs::remove_file(&path) {
                    Ok(()) => {}
                    Err(error) if error.kind() == std::io::ErrorKind::NotFound => {}
                    Err(error) => return Err(error).with_context(|| format!("removing {}", path.display())),
                }
            }
        }
        if let Some((svg, png)) = self.canvas.draw(&self.title, None)? {
            write("coverage.svg", svg.as_bytes())?;
            write("coverage.png", &png)?;
        }
        for level in self.canvas.snapshot_levels() {
            let title = format!("{}, at {level}% coverage", self.title);
            if let Some((svg, png)) = self.canvas.draw(&title, Some(level))? {
                write(&format!("coverage-{level}.svg"), svg.as_bytes())?;
                write(&format!("coverage-{level}.png"), &png)?;
            }
        }
        write("timeline.csv", self.timeline.csv().as_bytes())
    }
}
