use std::fmt;
use std::path::PathBuf;

/// One problem with one key: printed as `file: field = value (rule)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    /// The file that set the value (or the top-level file when the key is absent).
    pub file: PathBuf,
    /// Dotted key path, e.g. `camera[1].intrinsics.fx`.
    pub field: String,
    /// The offending value as TOML, or `<missing>`.
    pub value: String,
    /// The rule it breaks.
    pub rule: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} = {} ({})",
            self.file.display(),
            self.field,
            self.value,
            self.rule
        )
    }
}

/// Every error found in an airframe file and its includes, in discovery order.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigErrors(pub Vec<FieldError>);

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl ConfigErrors {
    /// True when any error names `field` exactly.
    pub fn names(&self, field: &str) -> bool {
        self.0.iter().any(|e| e.field == field)
    }
}
