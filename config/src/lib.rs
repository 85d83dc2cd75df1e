//! Airframe configuration: TOML files with `include`, raw serde structs, and a
//! validation step into typed config that collects every error it finds.
//!
//! Flow: [`load`] reads a file and its includes into one merged table (remembering
//! which file set each key), deserialises it into [`raw`] structs, then
//! [`validate`] turns those into an [`Airframe`] or a list of [`FieldError`]s.

pub mod address;
mod error;
mod load;
pub mod raw;
pub mod spec;
mod types;
mod validate;

pub use address::{AddressError, LinkAddress};
pub use error::{ConfigErrors, FieldError};
pub use load::{check, load};
pub use types::*;
