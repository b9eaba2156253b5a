//! BSA-CM's auctions for backtracking points (thesis 5.3.2, after Gerlein 2011).
//!
//! The thesis gives the rules, not the protocol; what is chosen here:
//! - A robot whose spiral has ended (or whose backtracking point was lost) is the auctioneer. It
//!   offers the [`super::Params::auction_points`] uncovered, unreserved backtracking points
//!   nearest to itself, and every teammate that is idle too (no spiral, no point to return to)
//!   bids its shortest-path length to each. Robots that are busy, done, or sitting out decline
//!   at once, so an auction normally closes as soon as the last answer arrives.
//! - The auction closes when every teammate not suspected dead has answered, or at the timeout
//!   [`super::Params::auction_timeout_ms`]; a teammate that missed a closing is suspected and not
//!   waited for again until it is heard from (dead robots do not bid).
//! - Winners are settled greedily: the cheapest (length, rank, point) triple wins, its robot and
//!   point leave the auction, and so on. The auctioneer takes its own point; every other winner
//!   gets an award. An auctioneer left without a point runs the next auction at once.
//! - A winner sits out the next auction another robot calls it to (5.3.2's fairness rule, kept
//!   locally so nobody has to track the timing of others' auctions); an auctioneer always bids
//!   in its own auction, since it calls it because it needs a point.

use std::collections::{BTreeMap, BTreeSet};

use crate::coverage::Rank;
use crate::grid::Cell;
use crate::time::Millis;

/// An auction this robot runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Auction {
    /// Its number among this auctioneer's auctions.
    pub id: u64,
    /// The backtracking points offered.
    pub points: Vec<Cell>,
    /// Bids by robot (the auctioneer's own included), one length per point, `u32::MAX` for a
    /// point the bidder cannot reach.
    pub bids: BTreeMap<Rank, Vec<u32>>,
    /// Teammates whose answer is awaited.
    pub expected: BTreeSet<Rank>,
    /// Teammates that answered (bid or declined).
    pub answered: BTreeSet<Rank>,
    /// When the auction closes regardless of missing answers.
    pub deadline: Millis,
}

impl Auction {
    /// Records a bid, truncated to the offered points (network input is not trusted).
    pub fn record_bid(&mut self, from: Rank, mut costs: Vec<u32>) {
        costs.resize(self.points.len(), u32::MAX);
        self.bids.insert(from, costs);
        self.answered.insert(from);
    }

    /// Whether every expected teammate has answered.
    pub fn is_complete(&self) -> bool {
        self.expected.is_subset(&self.answered)
    }

    /// Expected teammates that have not answered.
    pub fn silent(&self) -> impl Iterator<Item = Rank> + '_ {
        self.expected.difference(&self.answered).copied()
    }
}

/// The greedy settlement: (winner, point, length) in the order they were settled.
pub fn winners(points: &[Cell], bids: &BTreeMap<Rank, Vec<u32>>) -> Vec<(Rank, Cell, u32)> {
    let mut triples: Vec<(u32, Rank, usize)> = bids
        .iter()
        .flat_map(|(rank, costs)| costs.iter().enumerate().filter(|(_, c)| **c != u32::MAX).map(move |(i, c)| (*c, *rank, i)))
        .filter(|(_, _, i)| *i < points.len())
        .collect();
    triples.sort_unstable_by_key(|(cost, rank, i)| (*cost, *rank, points[*i]));
    let mut robots = BTreeSet::new();
    let mut taken = BTreeSet::new();
    let mut settled = Vec::new();
    for (cost, rank, i) in triples {
        if robots.contains(&rank) || taken.contains(&i) {
            continue;
        }
        robots.insert(rank);
        taken.insert(i);
        settled.push((rank, points[i], cost));
    }
    settled
}
