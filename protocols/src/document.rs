//! The shape of a protocol document, checked on the raw JSON before the types see it: serde
//! alone takes the last of two equal keys (`{"x_plus": 0.06, "x_plus": 0.01}` moves to 0.01)
//! and fills a struct from an array by position (`[metadata, specimen, steps]`), so both would
//! be accepted silently. One streaming pass refuses, with the path:
//!
//! - a key given twice in any object, at any level;
//! - an array where the language has an object (the document itself, a step, `sieving`, ...):
//!   which places those are is read from the protocol's own JSON Schema, so it follows the
//!   types;
//! - nesting deeper than [`MAX_JSON_DEPTH`], before serde's own recursion limit (128) turns it
//!   into an error without a path.
//!
//! The pass is linear in the input and keeps only the keys of the objects it is inside.

use std::cell::RefCell;
use std::collections::HashSet;
use std::fmt;
use std::sync::OnceLock;

use serde::de::{DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::Value;

use crate::error::{ValidationError, ValidationErrors};
use crate::spec::Protocol;

/// Deepest nesting of JSON objects and arrays accepted. The deepest valid protocol — four
/// repeats inside each other around a path step — nests about 20 levels.
pub const MAX_JSON_DEPTH: usize = 32;

/// Check the shape of protocol JSON. `Ok(())` also for text that is not JSON at all: the typed
/// parse that follows reports syntax errors with their line and column.
pub fn check(json: &str) -> Result<(), ValidationError> {
    let found = RefCell::new(None);
    let walk = Walk {
        path: String::new(),
        depth: 0,
        schema: vec![root_schema()],
        found: &found,
    };
    let mut de = serde_json::Deserializer::from_str(json);
    // A failed walk is either a shape error (in `found`) or a syntax error (left to the
    // typed parse); trailing text is the typed parse's business too.
    let _ = walk.deserialize(&mut de);
    match found.into_inner() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The protocol's JSON Schema, made once.
fn root_schema() -> &'static Value {
    static SCHEMA: OnceLock<Value> = OnceLock::new();
    SCHEMA.get_or_init(crate::spec::json_schema)
}

/// Where the walk is, and which schema nodes may describe the value there (empty: unknown, no
/// shape check; the typed parse names unknown fields).
struct Walk<'a> {
    path: String,
    depth: usize,
    schema: Vec<&'static Value>,
    found: &'a RefCell<Option<ValidationError>>,
}

/// The JSON kinds a schema node allows, as far as the shape check cares.
#[derive(Default)]
struct Kinds {
    object: bool,
    array: bool,
}

impl Walk<'_> {
    fn display_path(&self) -> String {
        if self.path.is_empty() {
            "(document)".into()
        } else {
            self.path.clone()
        }
    }

    fn refuse<E: serde::de::Error>(&self, path: String, message: String) -> E {
        *self.found.borrow_mut() = Some(ValidationError { path, message });
        E::custom("shape")
    }

    fn kinds(&self) -> Kinds {
        let mut k = Kinds::default();
        for s in &self.schema {
            collect_kinds(s, &mut k, 0);
        }
        k
    }

    fn deeper<E: serde::de::Error>(&self) -> Result<(), E> {
        if self.depth >= MAX_JSON_DEPTH {
            return Err(self.refuse(
                self.display_path(),
                format!("nests deeper than {MAX_JSON_DEPTH} levels of objects and arrays (MAX_JSON_DEPTH)"),
            ));
        }
        Ok(())
    }

    fn child(&self, path: String, schema: Vec<&'static Value>) -> Walk<'_> {
        Walk {
            path,
            depth: self.depth + 1,
            schema,
            found: self.found,
        }
    }

    /// Refuse a value that is not an object where only an object fits. Arrays anywhere, other
    /// values only at the document: elsewhere serde's own message ("invalid type: string,
    /// expected struct Hold") says it well.
    fn not_an_object<E: serde::de::Error>(&self, what: &str, is_array: bool) -> Result<(), E> {
        let k = self.kinds();
        if k.object && !k.array && (is_array || self.path.is_empty()) {
            let hint = if self.path.is_empty() {
                " (a protocol is { \"metadata\": …, \"specimen\": …, \"steps\": […] })"
            } else {
                ""
            };
            return Err(self.refuse(
                self.display_path(),
                format!("must be a JSON object, not {what}{hint}"),
            ));
        }
        Ok(())
    }
}

impl<'de> DeserializeSeed<'de> for Walk<'_> {
    type Value = ();

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<(), D::Error> {
        deserializer.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Walk<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        self.deeper()?;
        let mut seen: HashSet<String> = HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            let path = if self.path.is_empty() {
                key.clone()
            } else {
                format!("{}.{key}", self.path)
            };
            if seen.contains(&key) {
                return Err(self.refuse(
                    path,
                    format!("duplicate key `{key}`: each key may be given once"),
                ));
            }
            let schema = self
                .schema
                .iter()
                .flat_map(|s| property_schema(s, &key))
                .collect();
            map.next_value_seed(self.child(path, schema))?;
            seen.insert(key);
        }
        Ok(())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        self.not_an_object("an array", true)?;
        self.deeper()?;
        let items: Vec<&'static Value> = self.schema.iter().flat_map(|s| item_schema(s)).collect();
        let mut i = 0usize;
        loop {
            let walk = self.child(format!("{}[{i}]", self.path), items.clone());
            if seq.next_element_seed(walk)?.is_none() {
                return Ok(());
            }
            i += 1;
        }
    }

    fn visit_bool<E: serde::de::Error>(self, _: bool) -> Result<(), E> {
        self.not_an_object("a boolean", false)
    }

    fn visit_i64<E: serde::de::Error>(self, _: i64) -> Result<(), E> {
        self.not_an_object("a number", false)
    }

    fn visit_u64<E: serde::de::Error>(self, _: u64) -> Result<(), E> {
        self.not_an_object("a number", false)
    }

    fn visit_f64<E: serde::de::Error>(self, _: f64) -> Result<(), E> {
        self.not_an_object("a number", false)
    }

    fn visit_str<E: serde::de::Error>(self, _: &str) -> Result<(), E> {
        self.not_an_object("a string", false)
    }

    fn visit_unit<E: serde::de::Error>(self) -> Result<(), E> {
        self.not_an_object("null", false)
    }
}

/// Guards the schema walks against a reference cycle (the schema's `Step` refers to itself
/// through `Repeat`; kinds never need to follow more than a few references).
const MAX_SCHEMA_HOPS: usize = 8;

/// Follow a `$ref` to `#/$defs/...`.
fn resolve(s: &'static Value) -> &'static Value {
    let mut s = s;
    for _ in 0..MAX_SCHEMA_HOPS {
        let Some(r) = s.get("$ref").and_then(Value::as_str) else {
            return s;
        };
        let Some(name) = r.strip_prefix("#/$defs/") else {
            return s;
        };
        match root_schema().get("$defs").and_then(|d| d.get(name)) {
            Some(t) => s = t,
            None => return s,
        }
    }
    s
}

/// The alternatives of a node (`anyOf`, `oneOf`), or the node itself.
fn branches(s: &'static Value) -> Vec<&'static Value> {
    let s = resolve(s);
    let mut out = Vec::new();
    for key in ["anyOf", "oneOf"] {
        if let Some(list) = s.get(key).and_then(Value::as_array) {
            out.extend(list.iter().map(resolve));
        }
    }
    if out.is_empty() {
        out.push(s);
    }
    out
}

fn collect_kinds(s: &'static Value, k: &mut Kinds, hops: usize) {
    if hops > MAX_SCHEMA_HOPS {
        return;
    }
    let s = resolve(s);
    let mut nested = false;
    for key in ["anyOf", "oneOf"] {
        if let Some(list) = s.get(key).and_then(Value::as_array) {
            nested = true;
            for b in list {
                collect_kinds(b, k, hops + 1);
            }
        }
    }
    let has = |t: &str| match s.get("type") {
        Some(Value::String(x)) => x == t,
        Some(Value::Array(xs)) => xs.iter().any(|x| x == t),
        _ => false,
    };
    k.object |= has("object") || s.get("properties").is_some();
    k.array |= has("array");
    // A node that says nothing about its type accepts anything: no shape check there.
    if !nested && s.get("type").is_none() && s.get("properties").is_none() {
        k.array = true;
    }
}

/// The schema of the value at `key` of an object described by `s`.
fn property_schema(s: &'static Value, key: &str) -> Vec<&'static Value> {
    let mut out = Vec::new();
    for b in branches(s) {
        if let Some(p) = b.get("properties").and_then(|p| p.get(key)) {
            out.push(p);
        } else if let Some(a) = b.get("additionalProperties").filter(|a| a.is_object()) {
            out.push(a);
        }
    }
    out
}

/// The schema of the elements of an array described by `s`.
fn item_schema(s: &'static Value) -> Vec<&'static Value> {
    branches(s)
        .into_iter()
        .filter_map(|b| b.get("items"))
        .collect()
}

/// Parse protocol JSON, with the path of the offending field in the error. The document's
/// shape is checked first ([`check`]: duplicate keys, arrays where objects belong,
/// nesting depth), since serde would accept the first two silently.
pub fn parse(json: &str) -> Result<Protocol, ValidationErrors> {
    check(json).map_err(|e| ValidationErrors(vec![e]))?;
    let de = &mut serde_json::Deserializer::from_str(json);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        ValidationErrors::one(
            if path == "." {
                "(document)".into()
            } else {
                path
            },
            format!("{inner}"),
        )
    })
}
