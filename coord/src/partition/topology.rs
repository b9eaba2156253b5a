//! The topological graph G_T of the simple regions (thesis 6.6, step 9; 6.7).
//!
//! Every simple region that steps 7-8 cut the free space into becomes a vertex weighted by its
//! area, and two regions that touch become an edge: a robot passing from one to the other has
//! to go through the door, narrow passage or split line between them. The graph is what the
//! maximally balanced connected partitioning of step 10 ([`super::mbcp`]) works on; this module
//! only builds and inspects it.
//!
//! Vertex `i` (0-based) is the region labelled `i + 1`. Edges carry what separates the two
//! regions ([`BoundaryKind`]) so a partition can count the doors it cuts. The thesis gives every
//! edge weight one (6.7); the boundary's length is kept for reporting only.
//!
//! The graph is held as a `petgraph` [`UnGraph`] for callers that want its algorithms, plus
//! sorted adjacency lists so every traversal here visits neighbours in one fixed order.

use petgraph::graph::{NodeIndex, UnGraph};

use super::{Boundary, BoundaryKind, PartitionError};

/// What separates two adjacent regions: the data of one edge of G_T.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RegionEdge {
    /// A door (critical line) or a split. When several boundaries name the same pair, the edge is
    /// a door if any of them is: cutting it then separates the regions at a door.
    pub kind: BoundaryKind,
    /// Total length in cells of the boundaries between the two regions.
    pub length: usize,
}

/// G_T: one vertex per simple region weighted by its area in cells, one edge per pair of
/// adjacent regions.
#[derive(Debug, Clone)]
pub struct TopologicalGraph {
    graph: UnGraph<u64, RegionEdge>,
    weights: Vec<u64>,
    /// `adjacency[v]`: the neighbours of `v` in increasing order with their edge.
    adjacency: Vec<Vec<(usize, RegionEdge)>>,
    total_weight: u64,
}

impl TopologicalGraph {
    /// Builds G_T from the area in cells of each region (`region_areas[label - 1]`) and the
    /// boundaries between them. Boundaries may name a pair in either order and more than once;
    /// repeated pairs become one edge (see [`RegionEdge`]).
    ///
    /// Errors: no region ([`PartitionError::NoFreeCell`]); a region of zero area, a boundary
    /// naming a label outside `1..=region_areas.len()` or naming one region twice
    /// ([`PartitionError::InvalidParameter`]).
    pub fn new(region_areas: &[usize], boundaries: &[Boundary]) -> Result<TopologicalGraph, PartitionError> {
        if region_areas.is_empty() {
            return Err(PartitionError::NoFreeCell);
        }
        if let Some(label) = region_areas.iter().position(|a| *a == 0) {
            return Err(PartitionError::InvalidParameter { name: "region_areas", reason: format!("region {} has no cells", label + 1) });
        }
        let m = region_areas.len();
        let weights: Vec<u64> = region_areas.iter().map(|a| *a as u64).collect();
        let mut adjacency: Vec<Vec<(usize, RegionEdge)>> = vec![Vec::new(); m];
        for boundary in boundaries {
            let (a, b) = (boundary.a.min(boundary.b), boundary.a.max(boundary.b));
            if a == 0 || b as usize > m {
                return Err(PartitionError::InvalidParameter {
                    name: "boundaries",
                    reason: format!("boundary {}-{} names a region outside 1..={m}", boundary.a, boundary.b),
                });
            }
            if a == b {
                return Err(PartitionError::InvalidParameter {
                    name: "boundaries",
                    reason: format!("boundary {a}-{b} joins a region to itself"),
                });
            }
            let (u, v) = (a as usize - 1, b as usize - 1);
            match adjacency[u].iter_mut().find(|(w, _)| *w == v) {
                Some((_, edge)) => {
                    edge.length += boundary.length;
                    if boundary.kind == BoundaryKind::CriticalLine {
                        edge.kind = BoundaryKind::CriticalLine;
                    }
                }
                None => adjacency[u].push((v, RegionEdge { kind: boundary.kind, length: boundary.length })),
            }
        }
        // Mirror the edges kept on the lower vertex, then sort, so both ends agree.
        for u in 0..m {
            let forward: Vec<(usize, RegionEdge)> = adjacency[u].iter().copied().filter(|(v, _)| *v > u).collect();
            for (v, edge) in forward {
                adjacency[v].push((u, edge));
            }
        }
        for list in &mut adjacency {
            list.sort_by_key(|(v, _)| *v);
        }
        let mut graph = UnGraph::with_capacity(m, boundaries.len());
        for &w in &weights {
            graph.add_node(w);
        }
        for (u, list) in adjacency.iter().enumerate() {
            for &(v, edge) in list.iter().filter(|(v, _)| *v > u) {
                graph.add_edge(NodeIndex::new(u), NodeIndex::new(v), edge);
            }
        }
        let total_weight = weights.iter().sum();
        Ok(TopologicalGraph { graph, weights, adjacency, total_weight })
    }

    /// The petgraph graph: node `i` is region `i + 1`, weighted by its area.
    pub fn graph(&self) -> &UnGraph<u64, RegionEdge> {
        &self.graph
    }

    /// Number of vertices (simple regions), m.
    pub fn vertex_count(&self) -> usize {
        self.weights.len()
    }

    /// Number of edges (adjacent pairs).
    pub fn edge_count(&self) -> usize {
        self.graph.edge_count()
    }

    /// The area in cells of vertex `v` (region `v + 1`), W_v.
    pub fn weight(&self, v: usize) -> u64 {
        self.weights[v]
    }

    /// Every vertex's weight, in vertex order.
    pub fn weights(&self) -> &[u64] {
        &self.weights
    }

    /// The sum of the vertex weights, W.
    pub fn total_weight(&self) -> u64 {
        self.total_weight
    }

    /// The neighbours of `v` in increasing order, with the edge to each.
    pub fn neighbours(&self, v: usize) -> &[(usize, RegionEdge)] {
        &self.adjacency[v]
    }

    /// Every edge once, as (lower vertex, higher vertex, edge), in increasing order.
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize, RegionEdge)> + '_ {
        self.adjacency.iter().enumerate().flat_map(|(u, list)| list.iter().filter(move |(v, _)| *v > u).map(move |&(v, edge)| (u, v, edge)))
    }

    /// Number of connected components.
    pub fn component_count(&self) -> usize {
        petgraph::algo::connected_components(&self.graph)
    }

    /// Whether every region can be reached from every other.
    pub fn is_connected(&self) -> bool {
        self.component_count() == 1
    }

    /// Whether G_T is a tree (connected with m - 1 edges), the case [`super::mbcp::tree_partition`]
    /// solves exactly.
    pub fn is_tree(&self) -> bool {
        self.is_connected() && self.edge_count() + 1 == self.vertex_count()
    }

    /// Whether the vertices for which `inside` holds induce a connected subgraph (false for
    /// none).
    pub fn is_connected_subset(&self, inside: impl Fn(usize) -> bool) -> bool {
        let Some(start) = (0..self.vertex_count()).find(|v| inside(*v)) else {
            return false;
        };
        let mut seen = vec![false; self.vertex_count()];
        seen[start] = true;
        let mut stack = vec![start];
        let mut reached = 1;
        while let Some(v) = stack.pop() {
            for &(w, _) in self.neighbours(v) {
                if !seen[w] && inside(w) {
                    seen[w] = true;
                    reached += 1;
                    stack.push(w);
                }
            }
        }
        reached == (0..self.vertex_count()).filter(|v| inside(*v)).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boundary(a: u32, b: u32, kind: BoundaryKind) -> Boundary {
        Boundary { a, b, kind, length: 3 }
    }

    #[test]
    fn builds_one_edge_per_adjacent_pair() {
        let g = TopologicalGraph::new(
            &[4, 5, 6, 7],
            &[
                boundary(1, 2, BoundaryKind::Split),
                boundary(2, 1, BoundaryKind::CriticalLine),
                boundary(2, 3, BoundaryKind::CriticalLine),
                boundary(3, 4, BoundaryKind::Split),
            ],
        )
        .unwrap();
        assert_eq!(g.vertex_count(), 4);
        assert_eq!(g.edge_count(), 3);
        assert_eq!(g.total_weight(), 22);
        assert_eq!(g.weight(2), 6);
        // The repeated pair is one edge, a door because one of its boundaries is.
        assert_eq!(g.neighbours(0), &[(1, RegionEdge { kind: BoundaryKind::CriticalLine, length: 6 })]);
        assert_eq!(g.neighbours(1).iter().map(|(v, _)| *v).collect::<Vec<_>>(), vec![0, 2]);
        assert_eq!(g.edges().map(|(u, v, _)| (u, v)).collect::<Vec<_>>(), vec![(0, 1), (1, 2), (2, 3)]);
        assert!(g.is_connected());
        assert!(g.is_tree());
        assert!(g.is_connected_subset(|v| v == 1 || v == 2));
        assert!(!g.is_connected_subset(|v| v == 0 || v == 2));
        assert!(!g.is_connected_subset(|_| false));
    }

    #[test]
    fn a_cycle_is_not_a_tree_and_a_missing_edge_disconnects() {
        let cycle = [boundary(1, 2, BoundaryKind::Split), boundary(2, 3, BoundaryKind::Split), boundary(3, 1, BoundaryKind::Split)];
        let g = TopologicalGraph::new(&[1, 1, 1], &cycle).unwrap();
        assert!(g.is_connected());
        assert!(!g.is_tree());
        let g = TopologicalGraph::new(&[1, 1, 1], &cycle[..1]).unwrap();
        assert_eq!(g.component_count(), 2);
        assert!(!g.is_connected());
        assert!(!g.is_tree());
    }

    #[test]
    fn bad_inputs_are_named_errors() {
        assert_eq!(TopologicalGraph::new(&[], &[]).unwrap_err(), PartitionError::NoFreeCell);
        assert!(matches!(TopologicalGraph::new(&[1, 0], &[]), Err(PartitionError::InvalidParameter { name: "region_areas", .. })));
        assert!(matches!(
            TopologicalGraph::new(&[1, 1], &[boundary(1, 3, BoundaryKind::Split)]),
            Err(PartitionError::InvalidParameter { name: "boundaries", .. })
        ));
        assert!(matches!(
            TopologicalGraph::new(&[1, 1], &[boundary(0, 1, BoundaryKind::Split)]),
            Err(PartitionError::InvalidParameter { name: "boundaries", .. })
        ));
        assert!(matches!(
            TopologicalGraph::new(&[1, 1], &[boundary(2, 2, BoundaryKind::Split)]),
            Err(PartitionError::InvalidParameter { name: "boundaries", .. })
        ));
    }
}
