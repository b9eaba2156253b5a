//! Between coverage nodes (robot nodes and the planner): the coordination algorithm's own
//! messages, one variant per algorithm family.

/// FAST's token ring, the frontier baselines' broadcasts, the planners' allocations, BSA's
/// auctions (thesis chapters 4 and 5).
pub type Message = coord::coverage::node::CoverageMessage;
