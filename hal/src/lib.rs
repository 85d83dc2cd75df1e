pub mod camera;
pub mod clock;
pub mod frames;
pub mod recording;
