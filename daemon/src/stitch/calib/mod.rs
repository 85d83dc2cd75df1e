//! Rig calibration core (pure functions). Done: pairwise model estimation
//! (RANSAC homography with the position-weighted error, validity test,
//! affine fallback). Not done yet: the SURF-style detector, k-d tree
//! matching and the joint ring solve.

mod linalg;
pub mod pair;

pub use pair::{
    check_validity, estimate_pair, fit_affine, fit_homography, weighted_errors, Invalid, Match,
    ModelKind, PairModel, PairRejection, RansacParams,
};
