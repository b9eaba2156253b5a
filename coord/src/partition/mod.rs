//! Balanced partitioning of an unknown region among `n` robots (thesis chapter 6).
//!
//! The thesis's pipeline (6.6, figure 6.6) in two halves:
//! - steps 1-4, what the robots do on the floor: disperse from a compact start by a potential
//!   field, cut the plane into Euclidean Voronoi cells around their positions, follow the walls
//!   and cell boundaries (Bug-2) to find what of their cell they can reach, and auction the
//!   parts they cannot reach. Alone, this is the KH baseline (Hungerford 2016; thesis 6.3);
//! - steps 5-11, a computation on the merged map: Thrun 1998's Voronoi graph of free space,
//!   critical points and critical lines that close doors and narrow passages, simple regions
//!   (with corridors and large rooms split), the topological graph of those regions, its
//!   maximally balanced connected partitioning into `n` parts (6.7, eq. 6.1) and the assignment
//!   of parts to robots by the Hungarian method.
//!
//! Everything here is IO-free and deterministic like the rest of `coord`: the floor comes in as
//! a [`Floor`], randomness from a seed, and nothing reads a clock (the orchestrator times the
//! stages). Connectivity is 4-connected throughout ([`floor`]).

pub mod assign;
pub mod clearance;
pub mod critical;
pub mod darp;
pub mod dispersion;
pub mod floor;
pub mod kh;
pub mod mbcp;
pub mod pipeline;
pub mod regions;
pub mod robot;
pub mod score;
pub mod segment;
pub mod topology;
pub mod voronoi;

pub use floor::{CellIndex, Floor};
pub use mbcp::{GaParams, GraphPartition};
pub use segment::{segment, SegmentParams, Segmentation};
pub use topology::TopologicalGraph;

/// What can go wrong when partitioning: bad floors and bad requests, each named.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PartitionError {
    /// A floor with no rows or no columns.
    #[error("the floor has no cells")]
    EmptyFloor,
    /// The free mask does not have `height * width` entries.
    #[error("a {height}x{width} floor needs {} cells, got {cells}", height * width)]
    SizeMismatch {
        /// Rows asked for.
        height: usize,
        /// Columns asked for.
        width: usize,
        /// Cells given.
        cells: usize,
    },
    /// A cell size that is not a positive finite number of metres.
    #[error("cell size must be a positive number of metres, got {0}")]
    InvalidCellSize(f64),
    /// An ASCII floor drawing that does not parse.
    #[error("floor drawing row {row}: {reason}")]
    Ascii {
        /// The offending row.
        row: usize,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The floor has no free cell at all.
    #[error("the map has no free cell")]
    NoFreeCell,
    /// Zero robots asked for.
    #[error("at least one robot is needed")]
    ZeroRobots,
    /// More robots than free cells in the partitioned component.
    #[error("{robots} robots but only {free_cells} free cells to share")]
    TooManyRobots {
        /// Robots asked for.
        robots: usize,
        /// Free cells of the component being partitioned.
        free_cells: usize,
    },
    /// A pipeline stage asked for before the one it needs (a host bug, named).
    #[error("pipeline stage out of order: {0}")]
    StageOrder(&'static str),
    /// A parameter outside its allowed range.
    #[error("parameter {name}: {reason}")]
    InvalidParameter {
        /// The parameter's config key.
        name: &'static str,
        /// Why the value is refused.
        reason: String,
    },
    /// More robots than simple regions: a graph partition gives every robot at least one
    /// region, so the regions must be split further (step 8) first.
    #[error("{robots} robots but only {regions} simple regions to share")]
    TooFewRegions {
        /// Robots asked for.
        robots: usize,
        /// Vertices of the topological graph.
        regions: usize,
    },
    /// The topological graph is not connected, so no partition of it into connected parts
    /// can reach every region from one start (the pipeline partitions one free component).
    #[error("the topological graph has {components} components, not one")]
    DisconnectedGraph {
        /// Its number of connected components.
        components: usize,
    },
}

/// How two adjacent simple regions are separated, for the topological graph (step 9) and for
/// counting the doors a partition cuts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
pub enum BoundaryKind {
    /// A critical line of step 7: a door or a narrow passage.
    CriticalLine,
    /// The cut of step 8 through a corridor or a room too large for one robot.
    Split,
}

/// Two simple regions that touch (4-adjacent free cells), and what separates them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
pub struct Boundary {
    /// The smaller region label (1-based).
    pub a: u32,
    /// The larger region label (1-based).
    pub b: u32,
    /// Door or split.
    pub kind: BoundaryKind,
    /// Number of 4-adjacent cell pairs across the boundary (its length in cells).
    pub length: usize,
}

/// The index of the generator nearest to the centre of cell (`row`, `col`) by Euclidean
/// distance, generators given as (row, col) in cell units (cell centres at whole numbers); ties
/// go to the lower index. The rule of every Euclidean Voronoi partition in this chapter: the
/// robots' cells of step 2 and the two-generator splits of step 8. `None` with no generators.
pub fn nearest_generator(row: usize, col: usize, generators: &[(f64, f64)]) -> Option<usize> {
    let (r, c) = (row as f64, col as f64);
    let mut best: Option<(usize, f64)> = None;
    for (i, &(gr, gc)) in generators.iter().enumerate() {
        let d = (gr - r) * (gr - r) + (gc - c) * (gc - c);
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((i, d));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_generator_breaks_ties_low() {
        let generators = [(0.0, 0.0), (0.0, 4.0)];
        assert_eq!(nearest_generator(0, 1, &generators), Some(0));
        assert_eq!(nearest_generator(0, 2, &generators), Some(0));
        assert_eq!(nearest_generator(0, 3, &generators), Some(1));
        assert_eq!(nearest_generator(0, 3, &[]), None);
    }
}
