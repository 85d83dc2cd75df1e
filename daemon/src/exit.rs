//! Exit codes (CONTRACT; BSD sysexits).

pub const OK: u8 = 0;
/// Bad command line.
pub const USAGE: u8 = 64;
/// Bad input data: a corrupt recording, image or model.
pub const DATA: u8 = 65;
/// Internal error.
pub const SOFTWARE: u8 = 70;
/// Bad configuration: every error is listed as `file: field = value (rule)`.
pub const CONFIG: u8 = 78;
