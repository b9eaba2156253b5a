//! `orchestrator verify DIR`.
