//! Config errors: one line naming the file, the position, the dotted key,
//! what was found and what is expected.

use std::path::PathBuf;

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong
    /// type: one line, `FILE:LINE:COLUMN: message naming the dotted key`.
    #[error("{origin}{}: {message}", at(*line, *column))]
    Parse {
        /// File name or "inline config".
        origin: String,
        /// 1-based line of the offending text, if known.
        line: Option<usize>,
        /// 1-based column of the offending text, if known.
        column: Option<usize>,
        /// What is wrong, naming the dotted key (`source.fps`).
        message: String,
    },
    /// A value is out of range.
    #[error("{origin}{}: `{key}` = {value} is invalid: expected {expected}", at(*line, *column))]
    Invalid {
        /// File name or "inline config".
        origin: String,
        /// 1-based line of the key in the file, if it is in one.
        line: Option<usize>,
        /// 1-based column of the key.
        column: Option<usize>,
        /// Dotted key, e.g. `source.fps`.
        key: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: String,
    },
}

/// A value out of range in one section, before it is placed in a file: the
/// dotted key, the value given and what is accepted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Invalid {
    /// Dotted key, e.g. `source.fps`.
    pub key: &'static str,
    /// The value given.
    pub value: String,
    /// What is accepted.
    pub expected: String,
}

impl Invalid {
    /// `key` = `value` is invalid: expected `expected`.
    pub fn new(key: &'static str, value: impl ToString, expected: impl Into<String>) -> Invalid {
        Invalid {
            key,
            value: value.to_string(),
            expected: expected.into(),
        }
    }

    /// The error of `origin` (a file name), located in `text` if given.
    pub(crate) fn placed(self, origin: &str, text: Option<&str>) -> ConfigError {
        let (line, column) = text.and_then(|t| locate(t, self.key)).unzip();
        ConfigError::Invalid {
            origin: origin.to_owned(),
            line,
            column,
            key: self.key,
            value: self.value,
            expected: self.expected,
        }
    }
}

/// `Err(Invalid)` unless `ok`.
pub(crate) fn check(
    ok: bool,
    key: &'static str,
    value: impl ToString,
    expected: &str,
) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err(Invalid::new(key, value, expected))
    }
}

/// `:LINE:COLUMN` or nothing.
pub(crate) fn at(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

/// 1-based line and column of byte `offset` of `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// Where the dotted `key` (`raycast.min_confidence`) is written in `text`.
pub(crate) fn locate(text: &str, key: &str) -> Option<(usize, usize)> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut parts = key.split('.').peekable();
    while let Some(part) = parts.next() {
        let (k, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == part)?;
        if parts.peek().is_none() {
            return Some(line_col(text, k.span().start));
        }
        match v.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => return None,
        }
    }
    None
}

/// One-line error naming the dotted key `path` (serde's path of the value
/// being read) and where in `text` it is.
pub(crate) fn parse_error(
    text: &str,
    origin: &str,
    path: &str,
    e: &toml::de::Error,
) -> ConfigError {
    let (line, column) = e.span().map(|s| line_col(text, s.start)).unzip();
    let raw = e.message().trim();
    let message = if let Some(rest) = raw.strip_prefix("unknown field `") {
        // "unknown field `fsp`, expected one of `uri`, …"; serde's path
        // already ends with the unknown key.
        let (name, tail) = rest.split_once('`').unwrap_or((rest, ""));
        let table = match path.rsplit_once('.') {
            Some((parent, last)) if last == name => parent,
            _ if path == name => "",
            _ => path,
        };
        let key = if table.is_empty() {
            name.to_owned()
        } else {
            format!("{table}.{name}")
        };
        let known = tail.trim_start_matches(',').trim();
        let known = known
            .strip_prefix("expected one of ")
            .or_else(|| known.strip_prefix("expected "))
            .unwrap_or(known);
        let place = if table.is_empty() {
            "top-level tables".to_owned()
        } else {
            format!("keys of [{table}]")
        };
        format!("unknown key `{key}`; the {place} are {known}")
    } else if let Some((what, rest)) = raw
        .strip_prefix("invalid type: ")
        .map(|r| ("the wrong type", r))
        .or_else(|| {
            raw.strip_prefix("invalid value: ")
                .map(|r| ("an invalid value", r))
        })
    {
        // "invalid type: string \"fast\", expected f64"
        let (found, expected) = rest.rsplit_once(", expected ").unwrap_or((rest, "?"));
        format!(
            "`{path}` has {what}: found {found}, expected {}",
            expected_words(expected)
        )
    } else if let Some(rest) = raw.strip_prefix("unknown variant `") {
        // "unknown variant `moving`, expected `static` or `external`"
        let (found, tail) = rest.split_once('`').unwrap_or((rest, ""));
        let expected = tail.trim_start_matches(',').trim();
        let expected = expected.strip_prefix("expected ").unwrap_or(expected);
        let expected = expected.strip_prefix("one of ").unwrap_or(expected);
        format!("`{path}` has an invalid value: found \"{found}\", expected {expected}")
    } else if path.is_empty() {
        raw.to_owned()
    } else {
        format!("`{path}`: {raw}")
    };
    ConfigError::Parse {
        origin: origin.to_owned(),
        line,
        column,
        message,
    }
}

/// serde's name of an expected type in words.
fn expected_words(expected: &str) -> String {
    match expected {
        "f32" | "f64" => "a number".to_owned(),
        "u8" | "u16" | "u32" | "u64" | "usize" => "a whole number >= 0".to_owned(),
        "i8" | "i16" | "i32" | "i64" | "isize" => "a whole number".to_owned(),
        e if e.starts_with("struct ") => "a table".to_owned(),
        e => e.to_owned(),
    }
}
