//! Rig calibration core (pure functions). Done: pairwise model estimation
//! (RANSAC homography with the position-weighted error, validity test,
//! affine fallback) and the joint ring solve from the accepted pairs'
//! matches. Not done yet: the SURF-style detector and k-d tree matching
//! that produce those matches from images.

mod linalg;
pub mod pair;
pub mod ring;

pub use pair::{
    check_validity, estimate_pair, fit_affine, fit_homography, weighted_errors, Invalid, Match,
    ModelKind, PairModel, PairRejection, RansacParams,
};
pub use ring::{solve_ring, PairMatches, PairResidual, RingError, RingSolution};
