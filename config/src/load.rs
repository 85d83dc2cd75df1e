//! Reading an airframe file and its includes into one table, remembering which
//! file set each key, then deserialising it while collecting every error.

use crate::raw::RawAirframe;
use crate::{Airframe, ConfigErrors, FieldError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use toml::{Table, Value};

/// Which file set each leaf key (dotted path, `camera[1].fx` style).
pub(crate) type Provenance = BTreeMap<String, PathBuf>;

/// Load, merge and validate an airframe file. Errors name file, field, value and rule.
pub fn load(path: &Path) -> Result<Airframe, ConfigErrors> {
    match check(path)? {
        Some(a) => Ok(a),
        None => Err(ConfigErrors(vec![FieldError {
            file: path.to_path_buf(),
            field: "fragment".into(),
            value: "true".into(),
            rule: "a fragment is only for `include`; run an airframe file that includes it".into(),
        }])),
    }
}

/// Validate a file: `Some` for a complete airframe, `None` for a valid
/// fragment (`fragment = true`: meant to be included, so keys it leaves out
/// are not errors; what it does set is checked like any airframe's).
pub fn check(path: &Path) -> Result<Option<Airframe>, ConfigErrors> {
    let mut loader = Loader::default();
    let mut table = Table::new();
    loader.load_into(path, &mut table, &mut Vec::new(), None);
    let raw = deserialize_collecting(&mut table, &loader.prov, path, &mut loader.errors);
    let mut errors = loader.errors;
    let Some(raw) = raw else {
        return Err(ConfigErrors(errors));
    };
    // A file that failed to read or parse leaves gaps that would only cascade.
    if errors
        .iter()
        .any(|e| e.field == "<syntax>" || e.field == "<file>")
    {
        return Err(ConfigErrors(errors));
    }
    let fragment = loader.top_is_fragment;
    match crate::validate::validate(raw, &table, &loader.prov, path, fragment) {
        Ok(_) if errors.is_empty() && fragment => Ok(None),
        Ok(a) if errors.is_empty() => Ok(Some(a)),
        Ok(_) => Err(ConfigErrors(errors)),
        Err(mut more) => {
            errors.append(&mut more.0);
            Err(ConfigErrors(errors))
        }
    }
}

#[derive(Default)]
struct Loader {
    prov: Provenance,
    errors: Vec<FieldError>,
    top_is_fragment: bool,
}

impl Loader {
    /// Merge `path` (after its own includes) into `into`. `stack` holds the
    /// files being loaded, to catch include cycles; `named_by` is the includer.
    fn load_into(
        &mut self,
        path: &Path,
        into: &mut Table,
        stack: &mut Vec<PathBuf>,
        named_by: Option<(&Path, &str)>,
    ) {
        let err_file = named_by.map_or(path, |(f, _)| f).to_path_buf();
        let include_value = |name: &str| format!("{:?}", name);
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) => {
                let (field, value) = match named_by {
                    Some((_, name)) => ("include".to_owned(), include_value(name)),
                    None => (
                        "<file>".to_owned(),
                        format!("{:?}", path.display().to_string()),
                    ),
                };
                self.errors.push(FieldError {
                    file: err_file,
                    field,
                    value,
                    rule: format!("cannot read file: {e}"),
                });
                return;
            }
        };
        let canonical = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        if stack.contains(&canonical) {
            let (field, value) = match named_by {
                Some((_, name)) => ("include".to_owned(), include_value(name)),
                None => ("include".to_owned(), String::new()),
            };
            self.errors.push(FieldError {
                file: err_file,
                field,
                value,
                rule: "include cycle: the file includes itself through this chain".into(),
            });
            return;
        }
        let mut table: Table = match text.parse() {
            Ok(t) => t,
            Err(e) => {
                self.errors.push(FieldError {
                    file: path.to_path_buf(),
                    field: "<syntax>".into(),
                    value: String::new(),
                    rule: one_line(&e.to_string()),
                });
                return;
            }
        };
        // `fragment` describes the file itself, so it is never merged.
        match table.remove("fragment") {
            None => {}
            Some(Value::Boolean(f)) if named_by.is_none() => self.top_is_fragment = f,
            Some(Value::Boolean(_)) => {}
            Some(other) => self.errors.push(FieldError {
                file: path.to_path_buf(),
                field: "fragment".into(),
                value: other.to_string(),
                rule: "must be true or false".into(),
            }),
        }
        stack.push(canonical);
        if let Some(inc) = table.remove("include") {
            let dir = path.parent().unwrap_or(Path::new("."));
            match inc {
                Value::Array(items) => {
                    for item in items {
                        match item {
                            Value::String(name) => {
                                let child = dir.join(&name);
                                self.load_into(&child, into, stack, Some((path, &name)));
                            }
                            other => self.errors.push(FieldError {
                                file: path.to_path_buf(),
                                field: "include".into(),
                                value: other.to_string(),
                                rule: "must be an array of file paths".into(),
                            }),
                        }
                    }
                }
                other => self.errors.push(FieldError {
                    file: path.to_path_buf(),
                    field: "include".into(),
                    value: other.to_string(),
                    rule: "must be an array of file paths".into(),
                }),
            }
        }
        stack.pop();
        merge(into, table, "", path, &mut self.prov);
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_owned()
    } else {
        format!("{prefix}.{key}")
    }
}

/// Keys that describe the entries of `detector.classes`: a file that sets a
/// new class list starts them afresh instead of inheriting heights and
/// obstacle flags written for another model's classes.
const CLASS_KEYED: [&str; 2] = ["class-height-m", "obstacle-classes"];

/// Deep-merge `over` into `base`: tables merge by key, anything else replaces.
fn merge(base: &mut Table, over: Table, prefix: &str, file: &Path, prov: &mut Provenance) {
    if prefix == "detector" && over.contains_key("classes") {
        for key in CLASS_KEYED {
            if base.remove(key).is_some() {
                let full = join(prefix, key);
                prov.retain(|k, _| !is_under(k, &full));
            }
        }
    }
    for (key, value) in over {
        let full = join(prefix, &key);
        match (base.get_mut(&key), value) {
            (Some(Value::Table(b)), Value::Table(o)) => merge(b, o, &full, file, prov),
            (_, value) => {
                prov.retain(|k, _| !is_under(k, &full));
                record(&value, &full, file, prov);
                base.insert(key, value);
            }
        }
    }
}

fn is_under(key: &str, prefix: &str) -> bool {
    key == prefix
        || key
            .strip_prefix(prefix)
            .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
}

fn record(value: &Value, path: &str, file: &Path, prov: &mut Provenance) {
    prov.insert(path.to_owned(), file.to_path_buf());
    match value {
        Value::Table(t) => {
            for (k, v) in t {
                record(v, &join(path, k), file, prov);
            }
        }
        Value::Array(items) if items.iter().all(Value::is_table) => {
            for (i, v) in items.iter().enumerate() {
                record(v, &format!("{path}[{i}]"), file, prov);
            }
        }
        _ => {}
    }
}

/// The file that set `field` (or its nearest parent), else the top-level file.
pub(crate) fn origin(prov: &Provenance, field: &str, top: &Path) -> PathBuf {
    let mut f = field;
    loop {
        if let Some(p) = prov.get(f) {
            return p.clone();
        }
        match f.rfind(['.', '[']) {
            Some(i) => f = &f[..i],
            None => return top.to_path_buf(),
        }
    }
}

/// Look up a dotted/indexed path in a table.
pub(crate) fn lookup<'a>(table: &'a Table, field: &str) -> Option<&'a Value> {
    let mut segs = segments(field).into_iter();
    let first = segs.next()?;
    let mut cur = match first {
        Seg::Key(k) => table.get(k)?,
        Seg::Index(_) => return None,
    };
    for seg in segs {
        cur = match (seg, cur) {
            (Seg::Key(k), Value::Table(t)) => t.get(k)?,
            (Seg::Index(i), Value::Array(a)) => a.get(i)?,
            _ => return None,
        };
    }
    Some(cur)
}

enum Seg<'a> {
    Key(&'a str),
    Index(usize),
}

fn segments(field: &str) -> Vec<Seg<'_>> {
    let mut out = Vec::new();
    for part in field.split('.') {
        let mut rest = part;
        if let Some(i) = rest.find('[') {
            if i > 0 {
                out.push(Seg::Key(&rest[..i]));
            }
            rest = &rest[i..];
            while let Some(stripped) = rest.strip_prefix('[') {
                let Some(end) = stripped.find(']') else { break };
                if let Ok(n) = stripped[..end].parse() {
                    out.push(Seg::Index(n));
                }
                rest = &stripped[end + 1..];
            }
        } else if !part.is_empty() {
            out.push(Seg::Key(part));
        }
    }
    out
}

/// Remove a key so deserialisation can go on past it.
fn remove(table: &mut Table, field: &str) -> bool {
    let segs = segments(field);
    let Some((last, parents)) = segs.split_last() else {
        return false;
    };
    let mut cur: &mut Value = match parents.first() {
        None => {
            return match last {
                Seg::Key(k) => table.remove(*k).is_some(),
                Seg::Index(_) => false,
            }
        }
        Some(Seg::Key(k)) => match table.get_mut(*k) {
            Some(v) => v,
            None => return false,
        },
        Some(Seg::Index(_)) => return false,
    };
    for seg in &parents[1..] {
        cur = match (seg, cur) {
            (Seg::Key(k), Value::Table(t)) => match t.get_mut(*k) {
                Some(v) => v,
                None => return false,
            },
            (Seg::Index(i), Value::Array(a)) => match a.get_mut(*i) {
                Some(v) => v,
                None => return false,
            },
            _ => return false,
        };
    }
    match (last, cur) {
        (Seg::Key(k), Value::Table(t)) => t.remove(*k).is_some(),
        (Seg::Index(i), Value::Array(a)) if *i < a.len() => {
            // Keep indices stable for later messages: replace, don't shift.
            a[*i] = Value::Table(Table::new());
            true
        }
        _ => false,
    }
}

/// Deserialise into raw structs. Each key that fails (unknown name, wrong TOML
/// type) is reported and removed, and deserialisation is retried, so one pass
/// reports every such key instead of the first.
fn deserialize_collecting(
    table: &mut Table,
    prov: &Provenance,
    top: &Path,
    errors: &mut Vec<FieldError>,
) -> Option<RawAirframe> {
    const MAX_ERRORS: usize = 200;
    for _ in 0..MAX_ERRORS {
        let value = Value::Table(table.clone());
        match serde_path_to_error::deserialize::<_, RawAirframe>(value) {
            Ok(raw) => return Some(raw),
            Err(e) => {
                let parent = e.path().to_string();
                let parent = if parent == "." { String::new() } else { parent };
                let msg = e.inner().to_string();
                let (field, rule) = match unknown_field_name(&msg) {
                    // The path already ends in the unknown key's name.
                    Some(name) if parent.ends_with(name) => {
                        (parent.clone(), format!("unknown key; {}", expected(&msg)))
                    }
                    Some(name) => (
                        join(&parent, name),
                        format!("unknown key; {}", expected(&msg)),
                    ),
                    None => (parent.clone(), format!("wrong type: {}", one_line(&msg))),
                };
                let value = lookup(table, &field).map_or("<missing>".into(), |v| v.to_string());
                errors.push(FieldError {
                    file: origin(prov, &field, top),
                    field: field.clone(),
                    value,
                    rule,
                });
                if !remove(table, &field) {
                    // Cannot skip past it: stop with what was reported.
                    return None;
                }
            }
        }
    }
    None
}

fn unknown_field_name(msg: &str) -> Option<&str> {
    let rest = msg.strip_prefix("unknown field `")?;
    rest.split('`').next()
}

fn expected(msg: &str) -> String {
    msg.split_once(", ")
        .map_or_else(|| "not in the reference table".into(), |(_, r)| one_line(r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup_and_remove_follow_indexed_paths() {
        let mut t: Table =
            "[[camera]]\nname='a'\n[camera.intrinsics]\nfx=1.0\n[[camera]]\nname='b'\n"
                .parse()
                .unwrap();
        assert_eq!(
            lookup(&t, "camera[0].intrinsics.fx").unwrap().as_float(),
            Some(1.0)
        );
        assert_eq!(lookup(&t, "camera[1].name").unwrap().as_str(), Some("b"));
        assert!(remove(&mut t, "camera[0].intrinsics.fx"));
        assert!(lookup(&t, "camera[0].intrinsics.fx").is_none());
        assert!(!remove(&mut t, "camera[7].name"));
    }

    #[test]
    fn origin_falls_back_to_parent_then_top() {
        let mut p = Provenance::new();
        p.insert("vehicle".into(), "a.toml".into());
        p.insert("vehicle.name".into(), "b.toml".into());
        assert_eq!(
            origin(&p, "vehicle.name", Path::new("top")),
            PathBuf::from("b.toml")
        );
        assert_eq!(
            origin(&p, "vehicle.x", Path::new("top")),
            PathBuf::from("a.toml")
        );
        assert_eq!(origin(&p, "link.x", Path::new("top")), PathBuf::from("top"));
    }

    #[test]
    fn is_under_matches_whole_segments_only() {
        assert!(is_under("camera[0].fx", "camera"));
        assert!(is_under("camera", "camera"));
        assert!(!is_under("cameras", "camera"));
    }
}
