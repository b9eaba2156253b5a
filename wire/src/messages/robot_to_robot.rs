//! Robot node to robot node: the coordination algorithm's own messages.

/// FAST's token, beacons, acknowledgements and ring configurations (thesis 5.6-5.7).
pub type Message = coord::coverage::fast::FastMessage;
