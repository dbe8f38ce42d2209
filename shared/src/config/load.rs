//! Defaults, then a user's file, then `--set key=value` overrides, as TOML trees; then the schema.

use super::{Config, ConfigError};
use toml::{Table, Value};

/// The default scenario, compiled into every binary.
pub const DEFAULT_TOML: &str = include_str!("default.toml");

/// Named overlays, compiled in like the defaults: `--preset NAME` merges one before any file.
pub const PRESETS: [(&str, &str); 1] = [("paper", include_str!("presets/paper.toml"))];

/// Builds a [`Config`] from the defaults and the user's changes. Only `build` can produce a
/// `Config`, and it validates: an invalid configuration is not representable past this point.
#[derive(Debug, Default)]
pub struct ConfigBuilder {
    layers: Vec<(String, String)>,
    overrides: Vec<String>,
}

impl ConfigBuilder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Merges a TOML file over the defaults (tables merge key by key, other values replace).
    pub fn file(mut self, path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        self.layers.push((path.display().to_string(), text));
        Ok(self)
    }

    /// Merges a named preset ([`PRESETS`]); an unknown name is refused with the known ones.
    pub fn preset(mut self, name: &str) -> Result<Self, ConfigError> {
        let (_, text) =
            PRESETS
                .iter()
                .find(|(n, _)| *n == name)
                .ok_or_else(|| ConfigError::Preset {
                    given: name.to_string(),
                    known: PRESETS.map(|(n, _)| n).join(", "),
                })?;
        self.layers
            .push((format!("<preset {name}>"), (*text).to_string()));
        Ok(self)
    }

    /// Merges TOML text (a file's content, or a checkpoint's stored config).
    pub fn text(mut self, origin: &str, text: &str) -> Self {
        self.layers.push((origin.to_string(), text.to_string()));
        self
    }

    /// `key.path=value`; the value is TOML (`3`, `1e-3`, `"uniform"`, `[64, 64]`) or a bare word.
    pub fn set(mut self, assignment: &str) -> Self {
        self.overrides.push(assignment.to_string());
        self
    }

    pub fn build(self) -> Result<Config, ConfigError> {
        let mut tree: Table =
            DEFAULT_TOML
                .parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    path: "<embedded default.toml>".into(),
                    message: one_line(&e.to_string()),
                })?;
        for (origin, text) in &self.layers {
            let layer: Table = text
                .parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    path: origin.clone(),
                    message: one_line(&e.to_string()),
                })?;
            merge(&mut tree, layer);
        }
        for assignment in &self.overrides {
            apply_override(&mut tree, assignment)?;
        }
        let config: Config = Value::Table(tree)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Schema(one_line(&e.to_string())))?;
        let errors = config.validate();
        if errors.is_empty() {
            Ok(config)
        } else {
            Err(ConfigError::Invalid(errors))
        }
    }
}

fn merge(base: &mut Table, layer: Table) {
    for (key, value) in layer {
        match (base.get_mut(&key), value) {
            (Some(Value::Table(b)), Value::Table(l)) => merge(b, l),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

fn apply_override(tree: &mut Table, assignment: &str) -> Result<(), ConfigError> {
    let bad = |reason: &str| ConfigError::Override {
        given: assignment.to_string(),
        reason: reason.to_string(),
    };
    let (path, raw) = assignment
        .split_once('=')
        .ok_or_else(|| bad("expected key=value"))?;
    let path = path.trim();
    let raw = raw.trim();
    if path.is_empty() {
        return Err(bad("empty key"));
    }
    let value = parse_value(raw);
    let keys: Vec<&str> = path.split('.').collect();
    let (last, parents) = keys.split_last().expect("split yields one key at least");
    let mut table = tree;
    for key in parents {
        table = match table.get_mut(*key) {
            Some(Value::Table(t)) => t,
            Some(_) => return Err(bad(&format!("`{key}` is not a table"))),
            None => return Err(bad(&format!("unknown key `{key}`"))),
        };
    }
    if !table.contains_key(*last) {
        return Err(bad(&format!("unknown key `{path}`")));
    }
    table.insert((*last).to_string(), value);
    Ok(())
}

/// A TOML value if the text is one, else the text as a string (so `--set cells.mode=all_on` works).
fn parse_value(raw: &str) -> Value {
    match format!("v = {raw}").parse::<Table>() {
        Ok(mut t) => t.remove("v").expect("the key we just wrote"),
        Err(_) => Value::String(raw.to_string()),
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}
