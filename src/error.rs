//! Errors of the data loaders: every one names the file, and where it can, the line and column.

use std::fmt;
use std::path::PathBuf;

/// Where in an input file a problem was found (1-based line, column name or number).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub column: Option<String>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(col) = &self.column {
            write!(f, " (column `{col}`)")?;
        }
        Ok(())
    }
}

/// What was wrong with an input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DataErrorKind {
    #[error("cannot read the file: {0}")]
    Io(String),
    #[error("not valid TOML or not the expected structure: {0}")]
    Syntax(String),
    #[error("missing column `{0}`")]
    MissingColumn(String),
    #[error("unexpected column `{0}`")]
    ExtraColumn(String),
    #[error("expected {expected} fields, found {found}")]
    FieldCount { expected: usize, found: usize },
    #[error("`{0}` is not a number")]
    NotANumber(String),
    #[error("value {0} is not finite")]
    NotFinite(f64),
    #[error("expected a {expected} matrix, found {found}")]
    Shape { expected: String, found: String },
    #[error("rotation matrix is not orthonormal (|R R^T - I| = {deviation:.3e}, det = {det:.6})")]
    NotOrthonormal { deviation: f64, det: f64 },
    #[error("out of range: {0}")]
    OutOfRange(String),
    #[error("too large: {0}")]
    TooLarge(String),
    #[error("{0}")]
    Invalid(String),
}

/// A loader error: what was wrong, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{location}: {kind}")]
pub struct DataError {
    pub location: Location,
    pub kind: DataErrorKind,
}

impl DataError {
    pub fn new(file: impl Into<PathBuf>, line: Option<usize>, column: Option<&str>, kind: DataErrorKind) -> Self {
        DataError { location: Location { file: file.into(), line, column: column.map(str::to_owned) }, kind }
    }
}
