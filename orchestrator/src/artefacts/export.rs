//! `orchestrator export DIR --mcap FILE`.
