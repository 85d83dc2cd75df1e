//! halo's hardware abstraction: each concept is a trait or handle in its
//! module with one file per backend.

pub mod alloc;
pub mod camera;
pub mod clock;
pub mod frames;
pub mod link;
pub mod recording;
