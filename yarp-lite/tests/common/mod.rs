//! Shared helpers for the integration tests.
#![allow(dead_code)]

pub mod captures;
pub mod net;
