//! Loading RON files with errors that name the file, line and column.

use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// A RON file failed to load.
#[derive(Debug, thiserror::Error)]
pub enum RonError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid RON for the expected type.
    #[error("{path}:{line}:{col}: {message}")]
    Parse {
        /// File that failed (or `<inline>` for text).
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        col: usize,
        /// What went wrong.
        message: String,
    },
}

/// The RON options every Flotilla file is read with (implicit `Some`, so optional fields can be
/// written bare).
pub fn options() -> ron::Options {
    ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
}

/// Parse RON text; `origin` names the source in errors.
pub fn from_str<T: DeserializeOwned>(text: &str, origin: &Path) -> Result<T, RonError> {
    options().from_str(text).map_err(|e| RonError::Parse {
        path: origin.to_path_buf(),
        line: e.span.start.line,
        col: e.span.start.col,
        message: e.code.to_string(),
    })
}

/// Read and parse a RON file.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T, RonError> {
    let text = std::fs::read_to_string(path).map_err(|source| RonError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_str(&text, path)
}

/// Serialise to pretty RON (deterministic field order).
pub fn to_string<T: serde::Serialize>(value: &T) -> Result<String, ron::Error> {
    options().to_string_pretty(value, ron::ser::PrettyConfig::default().struct_names(false))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct P {
        a: f64,
    }

    #[test]
    fn parse_error_names_line_and_column() {
        let e = from_str::<P>("(\n  a: 1.0,\n  b: 2.0,\n)", Path::new("x.ron")).unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("x.ron:3:"), "{s}");
        assert!(s.contains('b'), "{s}");
    }
}
