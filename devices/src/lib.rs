//! `devices`: see the milestone issue in ROADMAP; this crate is filled in by a later milestone.
