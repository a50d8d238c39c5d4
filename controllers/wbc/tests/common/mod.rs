//! What the view tests share.

pub mod browser;
