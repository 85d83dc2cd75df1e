//! Swarm ground station (GCS): pure pieces fed by the keyframes the vehicles send.

pub mod mosaic;
