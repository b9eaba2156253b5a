//! Serving the world over wire (see the world-server binary).
