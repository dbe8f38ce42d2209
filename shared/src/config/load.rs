//! Defaults, then a user's file, then `--set key=value` overrides, as TOML trees; then the schema.

use super::{Config, ConfigError, FieldError};
use toml::{Table, Value};

/// The default scenario, compiled into every binary.
pub const DEFAULT_TOML: &str = include_str!("default.toml");

/// Named overlays, compiled in like the defaults: `--preset NAME` merges one before any file.
pub const PRESETS: [(&str, &str); 1] = [("paper", include_str!("presets/paper.toml"))];

/// What a crate beside the core (the lab) adds to the configuration: one table of its own with
/// its defaults, its presets, and its checks.
#[derive(Debug, Clone, Copy)]
pub struct ConfigExtension {
    /// The table it owns (`"lab"`): [`Config::lab`].
    pub table: &'static str,
    /// Its defaults: TOML holding that one table.
    pub defaults: &'static str,
    pub presets: &'static [(&'static str, &'static str)],
    /// Every violated constraint of its options (it may read the whole config), in field order.
    pub validate: fn(&Config) -> Vec<FieldError>,
}

/// The largest config file read: far above any real one (the defaults are 9 KiB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The table of the lab's options, which a binary without the lab refuses.
pub const LAB_TABLE: &str = "lab";

/// Builds a [`Config`] from the defaults and the user's changes. Only `build` can produce a
/// `Config`, and it validates: an invalid configuration is not representable past this point.
#[derive(Debug, Default)]
pub struct ConfigBuilder {
    layers: Vec<(String, String)>,
    overrides: Vec<String>,
    extension: Option<&'static ConfigExtension>,
}

impl ConfigBuilder {
    pub fn new() -> Self {
        Self::default()
    }

    /// The core's configuration and `extension`'s (the lab's), when there is one.
    pub fn with_extension(extension: Option<&'static ConfigExtension>) -> Self {
        ConfigBuilder {
            extension,
            ..Self::default()
        }
    }

    /// Merges a TOML file over the defaults (tables merge key by key, other values replace).
    /// Refuses what is not a regular file (a device, a pipe) or is larger than
    /// [`MAX_CONFIG_BYTES`], before reading it.
    pub fn file(mut self, path: &std::path::Path) -> Result<Self, ConfigError> {
        let read_error = |source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        };
        let meta = std::fs::metadata(path).map_err(read_error)?;
        if !meta.is_file() {
            return Err(ConfigError::NotAFile {
                path: path.display().to_string(),
            });
        }
        if meta.len() > MAX_CONFIG_BYTES {
            return Err(ConfigError::TooLarge {
                path: path.display().to_string(),
                bytes: meta.len(),
            });
        }
        // Read at most one byte past the bound: a file that grows meanwhile is refused too.
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(
            &mut std::io::Read::take(
                std::fs::File::open(path).map_err(read_error)?,
                MAX_CONFIG_BYTES + 1,
            ),
            &mut bytes,
        )
        .map_err(read_error)?;
        if bytes.len() as u64 > MAX_CONFIG_BYTES {
            return Err(ConfigError::TooLarge {
                path: path.display().to_string(),
                bytes: bytes.len() as u64,
            });
        }
        let text = String::from_utf8(bytes).map_err(|_| ConfigError::Syntax {
            path: path.display().to_string(),
            message: "not UTF-8 text".into(),
        })?;
        self.layers.push((path.display().to_string(), text));
        Ok(self)
    }

    /// Merges a named preset ([`PRESETS`], then the extension's); an unknown name is refused
    /// with the known ones.
    pub fn preset(mut self, name: &str) -> Result<Self, ConfigError> {
        let extra = self.extension.map_or(&[][..], |e| e.presets);
        let known: Vec<&str> = PRESETS.iter().chain(extra).map(|(n, _)| *n).collect();
        let Some((_, text)) = PRESETS.iter().chain(extra).find(|(n, _)| *n == name) else {
            let hint = if self.extension.is_none() {
                "; the lab's presets need a uavnes built with --features lab"
            } else {
                ""
            };
            return Err(ConfigError::Preset {
                given: name.to_string(),
                known: format!("{}{hint}", known.join(", ")),
            });
        };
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
        let parse = |origin: &str, text: &str| -> Result<Table, ConfigError> {
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    path: origin.into(),
                    message: one_line(&e.to_string()),
                })
        };
        let mut defaults = parse("<embedded default.toml>", DEFAULT_TOML)?;
        if let Some(ext) = self.extension {
            merge(
                &mut defaults,
                parse("<embedded lab defaults>", ext.defaults)?,
            );
        }
        let mut tree = defaults.clone();
        // Each step's tree, kept only to say which file or `--set` a schema error came from.
        let mut steps: Vec<(String, Table)> = Vec::new();
        for (origin, text) in &self.layers {
            let layer = parse(origin, text)?;
            check_layer(&defaults, &layer, origin, "")?;
            merge(&mut tree, layer);
            steps.push((origin.clone(), tree.clone()));
        }
        for assignment in &self.overrides {
            apply_override(&mut tree, assignment)?;
            steps.push((format!("--set {assignment}"), tree.clone()));
        }
        // The extension's table at its defaults is left out, so a default config is the same
        // value (and fingerprint) with and without the extension built in.
        if let Some(ext) = self.extension
            && tree.get(ext.table) == defaults.get(ext.table)
        {
            tree.remove(ext.table);
            for (_, t) in &mut steps {
                t.remove(ext.table);
            }
        }
        let config: Config = match Value::Table(tree).try_into() {
            Ok(c) => c,
            Err(e) => {
                let e: toml::de::Error = e;
                let origin = steps
                    .into_iter()
                    .find(|(_, t)| Value::Table(t.clone()).try_into::<Config>().is_err())
                    .map_or_else(|| "<embedded default.toml>".to_string(), |(o, _)| o);
                return Err(ConfigError::Schema {
                    origin,
                    message: one_line(&e.to_string()),
                });
            }
        };
        let mut errors = config.validate();
        if let Some(ext) = self.extension {
            errors.extend((ext.validate)(&config));
        }
        if errors.is_empty() {
            Ok(config)
        } else {
            Err(ConfigError::Invalid(errors))
        }
    }
}

/// Refuses a key the defaults do not have, or a value of another type than the default's, and
/// names the key and where it came from (serde's message has neither).
fn check_layer(
    defaults: &Table,
    layer: &Table,
    origin: &str,
    prefix: &str,
) -> Result<(), ConfigError> {
    for (key, value) in layer {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        let Some(default) = defaults.get(key) else {
            if prefix.is_empty() && key == LAB_TABLE {
                return Err(ConfigError::NoLab {
                    origin: origin.to_string(),
                });
            }
            return Err(ConfigError::UnknownKey {
                origin: origin.to_string(),
                key: path,
            });
        };
        if !same_kind(default, value) {
            return Err(ConfigError::WrongType {
                origin: origin.to_string(),
                key: path,
                expected: kind_name(default),
                found: kind_name(value),
            });
        }
        if let (Value::Table(d), Value::Table(l)) = (default, value) {
            check_layer(d, l, origin, &path)?;
        }
    }
    Ok(())
}

/// Whether `new` may replace `old`: the same TOML type, or an integer where a float is. Every
/// integer of the config is a count or a size, so a negative one is refused here, by name.
fn same_kind(old: &Value, new: &Value) -> bool {
    matches!(
        (old, new),
        (Value::Float(_), Value::Integer(_) | Value::Float(_))
            | (Value::Integer(_), Value::Integer(0..))
            | (Value::String(_), Value::String(_))
            | (Value::Boolean(_), Value::Boolean(_))
            | (Value::Array(_), Value::Array(_))
            | (Value::Table(_), Value::Table(_))
            | (Value::Datetime(_), Value::Datetime(_))
    )
}

fn kind_name(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(..0) => "a negative integer",
        Value::Integer(_) => "a non-negative integer",
        Value::Float(_) => "a number",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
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
    if keys[0] == LAB_TABLE && !tree.contains_key(LAB_TABLE) {
        return Err(ConfigError::NoLab {
            origin: format!("--set {assignment}"),
        });
    }
    let mut table = tree;
    for key in parents {
        table = match table.get_mut(*key) {
            Some(Value::Table(t)) => t,
            Some(_) => return Err(bad(&format!("`{key}` is not a table"))),
            None => return Err(bad(&format!("unknown key `{key}`"))),
        };
    }
    let Some(old) = table.get(*last) else {
        return Err(bad(&format!("unknown key `{path}`")));
    };
    if !same_kind(old, &value) {
        return Err(bad(&format!(
            "`{path}` must be {}, got {}",
            kind_name(old),
            kind_name(&value)
        )));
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
