//! Layer: all. Configuration from config/*.toml, and the site's map
//! ([`map`]). Errors name the file, the line and the key;
//! unknown keys are refused (a typo in a gain must not silently fall back to a
//! default). Tests and operators override single keys with `FORKMESH_SET`
//! (`serial.nav200.path="/tmp/x"; limits.v_max_mps=0.5`), which every child
//! process inherits.

mod control;
pub mod map;
mod mesh;
mod mission;
mod safety;
mod site;
mod vehicle;

pub use control::ControlConfig;
pub use mesh::*;
pub use mission::*;
pub use safety::SafetyConfig;
pub use site::SiteConfig;
pub use vehicle::*;

use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// Environment variable with `key=value` overrides separated by `;`.
pub const SET_ENV: &str = "FORKMESH_SET";
/// Environment variable with the configuration folder (default `config`).
pub const CONFIG_DIR_ENV: &str = "FORKMESH_CONFIG";

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    // The io error is in the message, not a `source` (anyhow would print it twice).
    #[error("{file}: cannot read: {error}")]
    Read {
        file: PathBuf,
        error: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}:{line}: key `{key}`: {reason}")]
    Invalid {
        file: PathBuf,
        line: usize,
        key: String,
        reason: String,
    },
    #[error("{SET_ENV}: `{entry}`: {reason}")]
    Override { entry: String, reason: String },
}

/// The configuration folder: `$FORKMESH_CONFIG`, else `./config`.
pub fn config_dir() -> PathBuf {
    std::env::var_os(CONFIG_DIR_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("config"))
}

/// FORKMESH_SET entries that put the simulator's device links and the
/// drivers' serial ports in `dir` (a test's or a tool's own folder, so that
/// meshes side by side never share a pseudo-terminal).
pub fn device_overrides(dir: &std::path::Path) -> Vec<String> {
    let mut set = vec![format!("sim.devices_dir=\"{}\"", dir.display())];
    for port in ["nav200", "lrf", "plc"] {
        set.push(format!(
            "serial.{port}.path=\"{}\"",
            dir.join(port).display()
        ));
    }
    set
}

/// A parsed TOML file that remembers its text, so that a semantic error found
/// after deserializing can still point at a line.
pub struct Source {
    pub file: PathBuf,
    text: String,
    /// Keys `parse` took from `FORKMESH_SET`: an error about one says so.
    overridden: std::cell::RefCell<Vec<String>>,
}

impl Source {
    pub fn read(file: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(file).map_err(|error| ConfigError::Read {
            file: file.to_path_buf(),
            error,
        })?;
        Ok(Self {
            file: file.to_path_buf(),
            text,
            overridden: Default::default(),
        })
    }

    pub fn from_text(file: &Path, text: &str) -> Self {
        Self {
            file: file.to_path_buf(),
            text: text.to_string(),
            overridden: Default::default(),
        }
    }

    /// Deserialize, applying `overrides` (dotted key, TOML value) first.
    pub fn parse<T: DeserializeOwned>(
        &self,
        overrides: &[(String, String)],
    ) -> Result<T, ConfigError> {
        let mut table: toml::Table = self
            .text
            .parse()
            .map_err(|e: toml::de::Error| self.parse_error(e))?;
        let mut applied = Vec::new();
        for (key, value) in overrides {
            let old = apply_override(&mut table, key, value)?;
            applied.push(describe_override(key, table_get(&table, key), old.as_ref()));
            self.overridden.borrow_mut().push(key.clone());
        }
        report_overrides(&self.file, &applied);
        let text = toml::to_string(&table).map_err(|e| ConfigError::Parse {
            file: self.file.clone(),
            message: e.to_string(),
        })?;
        if overrides.is_empty() {
            toml::from_str(&self.text).map_err(|e| self.parse_error(e))
        } else {
            // Line numbers refer to the file as overridden; say so.
            toml::from_str(&text).map_err(|e| ConfigError::Parse {
                file: self.file.clone(),
                message: format!("(with {SET_ENV} applied) {}", flatten(&e.to_string())),
            })
        }
    }

    /// Refuse a key that moved (`moved`: old and new dotted keys), set by
    /// `overrides` or written in the file, naming the key it moved to:
    /// `deny_unknown_fields` alone would name only the old one, and a
    /// loader that tolerated it would run on a value nobody reads.
    pub fn refuse_moved(
        &self,
        overrides: &[(String, String)],
        moved: &[(&str, &str)],
    ) -> Result<(), ConfigError> {
        for (key, value) in overrides {
            if let Some((old, new)) = moved.iter().find(|(old, _)| old == key) {
                return Err(ConfigError::Override {
                    entry: format!("{key}={value}"),
                    reason: format!("{old} moved to {new} (set {new}={value})"),
                });
            }
        }
        // A file that does not parse is `parse`'s error, with its line.
        let Ok(table) = self.text.parse::<toml::Table>() else {
            return Ok(());
        };
        for (old, new) in moved {
            if table_get(&table, old).is_some() {
                let (section, leaf) = new.rsplit_once('.').unwrap_or(("", new));
                return Err(ConfigError::Invalid {
                    file: self.file.clone(),
                    line: self.line_of(old),
                    key: old.to_string(),
                    reason: format!("{old} moved to {new} (write `{leaf}` under [{section}])"),
                });
            }
        }
        Ok(())
    }

    fn parse_error(&self, e: toml::de::Error) -> ConfigError {
        let line = e.span().map(|s| {
            self.text[..s.start.min(self.text.len())]
                .matches('\n')
                .count()
                + 1
        });
        let message = match line {
            Some(line) => format!("line {line}: {}", e.message()),
            None => e.message().to_string(),
        };
        ConfigError::Parse {
            file: self.file.clone(),
            message,
        }
    }

    /// An error about `key` (dotted, e.g. `control.k_v2`), with the line where it
    /// is written (or its table's header, or 1).
    pub fn invalid(&self, key: &str, reason: impl Into<String>) -> ConfigError {
        let mut reason = reason.into();
        let set = self.overridden.borrow();
        // `serial.plc.path` set, or a whole table (`sim.faults`) that holds the key.
        if set.iter().any(|k| {
            k == key || key.starts_with(&format!("{k}.")) || key.starts_with(&format!("{k}["))
        }) {
            reason += &format!(" (the value comes from {SET_ENV})");
        }
        ConfigError::Invalid {
            file: self.file.clone(),
            line: self.line_of(key),
            key: key.to_string(),
            reason,
        }
    }

    /// An error about `key` (e.g. `via_points[3].x_m`) of an entry of an
    /// inline array, with the line of the first mention of `needle` (the
    /// entry's `name = "..."`) at or after `array`'s line.
    pub fn invalid_near(
        &self,
        array: &str,
        needle: &str,
        key: &str,
        reason: impl Into<String>,
    ) -> ConfigError {
        let from = self.line_of(array);
        let line = self
            .text
            .lines()
            .enumerate()
            .skip(from - 1)
            .find(|(_, l)| l.contains(needle))
            .map_or(from, |(i, _)| i + 1);
        ConfigError::Invalid {
            file: self.file.clone(),
            line,
            key: key.to_string(),
            reason: reason.into(),
        }
    }

    /// Every number within its bounds; else the first that is not, with its
    /// key and line. Integers are passed as f64 (exact up to 2^53, and a
    /// larger one is out of every range here anyway).
    pub fn check_bounds(&self, rules: &[(&str, f64, Bounds)]) -> Result<(), ConfigError> {
        for &(key, v, bounds) in rules {
            if !bounds.contains(v) {
                return Err(self.invalid(key, format!("must be a number in {bounds}, is {v}")));
            }
        }
        Ok(())
    }

    /// An error about `key` of the `index`th `[[table]]` entry, e.g.
    /// `process[2].depends_on`, with the line of that entry's key.
    pub fn invalid_in_array(
        &self,
        table: &str,
        index: usize,
        key: &str,
        reason: impl Into<String>,
    ) -> ConfigError {
        let header = format!("[[{table}]]");
        let mut count = 0;
        let mut line = 1;
        let mut inside = false;
        for (i, raw) in self.text.lines().enumerate() {
            let l = raw.trim();
            if l.starts_with('[') {
                inside = l.split('#').next().unwrap_or("").trim() == header && {
                    count += 1;
                    count == index + 1
                };
                if inside {
                    line = i + 1;
                }
                continue;
            }
            if inside && l.split_once('=').is_some_and(|(k, _)| k.trim() == key) {
                line = i + 1;
                break;
            }
        }
        ConfigError::Invalid {
            file: self.file.clone(),
            line,
            key: format!("{table}[{index}].{key}"),
            reason: reason.into(),
        }
    }

    /// The line of a dotted key: finds the `[table]` header, then `leaf =`
    /// below it. A key inside an inline table (`geometry.lrf_mount.x_m`, with
    /// `lrf_mount = { x_m = ... }` under `[geometry]`) is found by its
    /// table's line; an index (`faults[2]`) is dropped.
    pub fn line_of(&self, key: &str) -> usize {
        let key = match key.find('[') {
            Some(i) => &key[..i],
            None => key,
        };
        let mut k = key;
        loop {
            if let Some(line) = self.find_key(k) {
                return line;
            }
            match k.rsplit_once('.') {
                Some((parent, _)) => k = parent,
                None => return self.find_key_or_header(key),
            }
        }
    }

    fn find_key(&self, key: &str) -> Option<usize> {
        let line = self.find_key_or_header(key);
        let (_, leaf) = key.rsplit_once('.').unwrap_or(("", key));
        let text = self.text.lines().nth(line - 1).unwrap_or("");
        (text.split_once('=').is_some_and(|(k, _)| k.trim() == leaf)).then_some(line)
    }

    fn find_key_or_header(&self, key: &str) -> usize {
        let (table, leaf) = match key.rsplit_once('.') {
            Some((t, l)) => (t, l),
            None => ("", key),
        };
        let mut in_table = table.is_empty();
        let mut header_line = 1;
        for (i, raw) in self.text.lines().enumerate() {
            let line = raw.trim();
            if line.starts_with('[') {
                // `[control]   # a comment`: the name without the comment.
                let header = line.split('#').next().unwrap_or("").trim();
                let name = header.trim_matches(|c| c == '[' || c == ']').trim();
                in_table = name == table;
                if in_table {
                    header_line = i + 1;
                }
                continue;
            }
            if in_table
                && let Some((k, _)) = line.split_once('=')
                && k.trim() == leaf
            {
                return i + 1;
            }
        }
        header_line
    }
}

/// A finite number above zero (NaN is not).
pub fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// The range a configured number must lie in: what is physically possible
/// for the vehicle and what the code can compute with (a period that cannot
/// reach zero, a deadline in nanoseconds that cannot overflow). NaN and the
/// infinities are in none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bounds {
    /// Above zero, at most this.
    Positive(f64),
    /// Zero or above, at most this.
    NonNegative(f64),
    /// From the first to the second, both included.
    Within(f64, f64),
}

impl Bounds {
    pub fn contains(self, v: f64) -> bool {
        v.is_finite()
            && match self {
                Bounds::Positive(max) => v > 0.0 && v <= max,
                Bounds::NonNegative(max) => (0.0..=max).contains(&v),
                Bounds::Within(lo, hi) => (lo..=hi).contains(&v),
            }
    }
}

impl std::fmt::Display for Bounds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Bounds::Positive(max) => write!(f, "(0, {max}]"),
            Bounds::NonNegative(max) => write!(f, "[0, {max}]"),
            Bounds::Within(lo, hi) => write!(f, "[{lo}, {hi}]"),
        }
    }
}

/// Longest deadline or timeout in milliseconds a key may have: one hour
/// (in nanoseconds 3.6e12, far from u64's 1.8e19).
pub const MAX_MS: f64 = 3_600_000.0;

fn flatten(s: &str) -> String {
    s.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// `key = new (was old)`, for the log.
fn describe_override(key: &str, new: Option<&toml::Value>, old: Option<&toml::Value>) -> String {
    let new = new.map_or_else(String::new, ToString::to_string);
    let was = old.map_or_else(|| "not in the file".to_string(), |o| format!("was {o}"));
    format!("{key} = {new} ({was})")
}

/// An override is never silent: each process says once, in its log, what
/// it runs with instead of the file.
fn report_overrides(file: &Path, applied: &[String]) {
    static SAID: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    if applied.is_empty() {
        return;
    }
    let line = format!(
        "{SET_ENV} overrides {}: {}",
        file.display(),
        applied.join("; ")
    );
    let mut said = SAID.lock().unwrap_or_else(|p| p.into_inner());
    if !said.contains(&line) {
        tracing::info!("{line}");
        said.push(line);
    }
}

fn table_get<'t>(table: &'t toml::Table, key: &str) -> Option<&'t toml::Value> {
    let mut parts = key.split('.');
    let mut cur = table.get(parts.next()?)?;
    for p in parts {
        cur = cur.as_table()?.get(p)?;
    }
    Some(cur)
}

/// Set `key` (dotted) to `value`; the value it replaces, if any.
fn apply_override(
    table: &mut toml::Table,
    key: &str,
    value: &str,
) -> Result<Option<toml::Value>, ConfigError> {
    let err = |reason: &str| ConfigError::Override {
        entry: format!("{key}={value}"),
        reason: reason.to_string(),
    };
    let value: toml::Value = match format!("v = {value}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").ok_or_else(|| err("no value"))?,
        Err(_) => toml::Value::String(value.to_string()),
    };
    let mut parts: Vec<&str> = key.split('.').collect();
    let leaf = parts
        .pop()
        .filter(|l| !l.is_empty())
        .ok_or_else(|| err("empty key"))?;
    let mut cur = table;
    for p in parts {
        cur = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| err("a part of the key is not a table"))?;
    }
    Ok(cur.insert(leaf.to_string(), value))
}

/// The files `FORKMESH_SET` entries can name (`mesh:key=value`); an entry
/// without one is for vehicle.toml.
pub const OVERRIDE_FILES: [&str; 3] = ["vehicle", "mesh", "mission"];

/// Overrides from `FORKMESH_SET` whose key starts with `prefix.` (prefix
/// stripped), e.g. prefix `vehicle` takes `vehicle.limits.v_max_mps=0.5`.
/// Keys without a file prefix apply to vehicle.toml.
pub fn overrides_for(prefix: &str) -> Result<Vec<(String, String)>, ConfigError> {
    let Some(all) = std::env::var_os(SET_ENV) else {
        return Ok(Vec::new());
    };
    parse_overrides(&all.to_string_lossy(), prefix)
}

pub fn parse_overrides(all: &str, prefix: &str) -> Result<Vec<(String, String)>, ConfigError> {
    let mut out = Vec::new();
    for entry in all.split(';').map(str::trim).filter(|e| !e.is_empty()) {
        let (key, value) = entry.split_once('=').ok_or_else(|| ConfigError::Override {
            entry: entry.to_string(),
            reason: "expected key=value".into(),
        })?;
        let key = key.trim();
        let (file, rest) = match key.split_once(':') {
            Some((f, r)) => (f.trim(), r.trim()),
            None => ("vehicle", key),
        };
        // An entry every loader skips would be dropped without a word.
        if !OVERRIDE_FILES.contains(&file) {
            return Err(ConfigError::Override {
                entry: entry.to_string(),
                reason: format!("no file `{file}` (one of {})", OVERRIDE_FILES.join(", ")),
            });
        }
        if file == prefix {
            out.push((rest.to_string(), value.trim().to_string()));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct Demo {
        a: Inner,
    }
    #[derive(Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        x: f64,
        #[serde(default)]
        name: String,
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let src = Source::from_text(Path::new("demo.toml"), "[a]\nx = 1.0\ny = 2\n");
        let err = src.parse::<Demo>(&[]).unwrap_err().to_string();
        assert!(err.starts_with("demo.toml: line 3"), "{err}");
        assert!(err.contains('y'), "{err}");
    }

    #[test]
    fn wrong_type_names_line() {
        let src = Source::from_text(Path::new("demo.toml"), "[a]\nx = \"fast\"\n");
        let err = src.parse::<Demo>(&[]).unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
    }

    #[test]
    fn overrides_replace_and_add() {
        let src = Source::from_text(Path::new("demo.toml"), "[a]\nx = 1.0\n");
        let d: Demo = src
            .parse(&[
                ("a.x".into(), "2.5".into()),
                ("a.name".into(), "/tmp/p".into()),
            ])
            .unwrap();
        assert_eq!(d.a.x, 2.5);
        assert_eq!(d.a.name, "/tmp/p");
    }

    #[test]
    fn override_list_is_split_by_file() {
        let o = parse_overrides("limits.v=1; mesh:x.y=2 ;", "vehicle").unwrap();
        assert_eq!(o, vec![("limits.v".to_string(), "1".to_string())]);
        let o = parse_overrides("limits.v=1; mesh:x.y=2", "mesh").unwrap();
        assert_eq!(o, vec![("x.y".to_string(), "2".to_string())]);
        assert!(parse_overrides("novalue", "vehicle").is_err());
    }

    #[test]
    fn an_override_for_an_unknown_file_is_refused_by_every_loader() {
        for prefix in OVERRIDE_FILES {
            let e = parse_overrides("limits.v=1; vehicel:limits.v=2", prefix)
                .unwrap_err()
                .to_string();
            assert!(e.contains("vehicel") && e.contains("no file"), "{e}");
        }
    }

    #[test]
    fn an_override_returns_what_it_replaces() {
        let mut t: toml::Table = "[a]\nx = 1.0\n".parse().unwrap();
        let old = apply_override(&mut t, "a.x", "2.5").unwrap();
        assert_eq!(old, Some(toml::Value::Float(1.0)));
        assert_eq!(table_get(&t, "a.x"), Some(&toml::Value::Float(2.5)));
        assert_eq!(
            describe_override("a.x", table_get(&t, "a.x"), old.as_ref()),
            "a.x = 2.5 (was 1.0)"
        );
        assert_eq!(apply_override(&mut t, "a.y", "1").unwrap(), None);
    }

    #[test]
    fn invalid_points_at_key_line() {
        let src = Source::from_text(
            Path::new("v.toml"),
            "id = 1\n[control]\nk_v1 = 1\nk_v2 = 1\n",
        );
        let e = src
            .invalid("control.k_v2", "must exceed 2 k_v1")
            .to_string();
        assert_eq!(e, "v.toml:4: key `control.k_v2`: must exceed 2 k_v1");
        assert_eq!(src.line_of("control.missing"), 2);
    }
}
