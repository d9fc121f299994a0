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
        message: message(text, &e),
    })
}

/// The message of a parse error. A value refused by a checked type of [`crate::units`] is
/// reported with the field it was given for (`dt_s = -0.01 s must be finite and > 0`): the
/// parser knows only the value, the text before it names the field.
pub fn message(text: &str, e: &ron::error::SpannedError) -> String {
    let m = e.code.to_string();
    if let ron::Error::Message(msg) = &e.code
        && let Some(rest) = msg.strip_prefix(crate::units::MESSAGE_PREFIX)
        && let Some(field) = field_before(text, e.span.start.line, e.span.start.col)
    {
        return format!("{field} = {rest}");
    }
    // a syntax error where the text ends: say so (a truncated file read "Expected comma")
    if !matches!(e.code, ron::Error::Message(_))
        && byte_offset(text, e.span.end.line, e.span.end.col) >= text.trim_end().len()
    {
        return format!("{m}, at the end of the file: is it truncated?");
    }
    m
}

/// The byte offset of 1-based (`line`, `col`) (`col` in characters) in `text`.
fn byte_offset(text: &str, line: usize, col: usize) -> usize {
    let start = text
        .split_inclusive('\n')
        .take(line.saturating_sub(1))
        .map(str::len)
        .sum::<usize>();
    let line_text = text
        .get(start..)
        .unwrap_or("")
        .split('\n')
        .next()
        .unwrap_or("");
    start
        + line_text
            .char_indices()
            .nth(col.saturating_sub(1))
            .map_or(line_text.len(), |(i, _)| i)
}

/// The field name of `name: value` when (`line`, `col`) is within or just after `value`.
fn field_before(text: &str, line: usize, col: usize) -> Option<&str> {
    let start = text
        .split_inclusive('\n')
        .take(line.saturating_sub(1))
        .map(str::len)
        .sum::<usize>();
    let line_text = text.get(start..)?.split('\n').next()?;
    let at = line_text
        .char_indices()
        .nth(col.saturating_sub(1))
        .map_or(line_text.len(), |(i, _)| i);
    let before = line_text.get(..at)?;
    // back over the number (digits, sign, point, exponent, inf/NaN) and blanks to the `:`
    let colon = before.rfind(|c: char| {
        !(c.is_ascii_alphanumeric() || matches!(c, '.' | '+' | '-' | '_') || c.is_whitespace())
    })?;
    if before.as_bytes()[colon] != b':' {
        return None;
    }
    let name = before[..colon].trim_end();
    let from = name
        .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .map_or(0, |i| i + 1);
    let field = &name[from..];
    (!field.is_empty() && !field.starts_with(|c: char| c.is_ascii_digit())).then_some(field)
}

/// Largest input file read (scenario, vessel, manoeuvre, automaton, property files): 16 MiB.
/// The shipped ones are a few KB; a bigger file is refused before it is read, so that no input
/// makes a loader allocate without bound.
pub const MAX_INPUT_BYTES: u64 = 16 << 20;

/// Read an input file as text: only a regular file (links followed; not a FIFO or a device,
/// which could block or never end) of at most [`MAX_INPUT_BYTES`]; the error says which and
/// the size.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    use std::io::{Error, ErrorKind, Read};
    let m = std::fs::metadata(path)?;
    if !m.is_file() {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            "not a regular file (FIFOs, devices and directories are not read)",
        ));
    }
    if m.len() > MAX_INPUT_BYTES {
        return Err(Error::new(
            ErrorKind::InvalidData,
            format!("{} bytes, at most {MAX_INPUT_BYTES}", m.len()),
        ));
    }
    let mut text = String::new();
    // bounded again while reading: the file may grow after the check
    std::fs::File::open(path)?
        .take(MAX_INPUT_BYTES + 1)
        .read_to_string(&mut text)?;
    if text.len() as u64 > MAX_INPUT_BYTES {
        return Err(Error::new(
            ErrorKind::InvalidData,
            format!("more than {MAX_INPUT_BYTES} bytes"),
        ));
    }
    Ok(text)
}

/// Read and parse a RON file.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T, RonError> {
    let text = read_text(path).map_err(|source| RonError::Io {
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

    #[test]
    fn a_truncated_file_is_said_to_end_early() {
        let e = from_str::<P>("(\n  a: 1.0", Path::new("x.ron")).unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("x.ron:2:"), "{s}");
        assert!(s.contains("end of the file: is it truncated?"), "{s}");
        // an error inside the file is not
        let e = from_str::<P>("(\n  a: 1.0,\n  b: 2.0,\n)", Path::new("x.ron")).unwrap_err();
        assert!(!e.to_string().contains("truncated"), "{e}");
    }
}
