//! `halo gcs`: the swarm's ground station. Pure pieces (target fusion, the
//! aerial mosaic, the vehicle table) and the station that feeds them from
//! Zenoh.

pub mod fusion;
pub mod live;
pub mod mosaic;
pub mod station;
pub mod table;
