//! The extension point of a rig description: a backend's own section (`[twin]`, `[real]`) is
//! kept as raw TOML by the description and parsed and checked by the backend's crate, which
//! implements [`BackendSection`] for its config type. The rig model so knows no backend's
//! settings, and a backend's problems still carry their dotted keys and, where the file has
//! them, their line.
//!
//! A whole file is checked in one pass with [`ValidRig::from_toml_with`] and the backends'
//! [`SectionCheck`]s (`&[check::<TwinConfig>, check::<RealConfig>]`): every problem of the
//! core and of each section is reported together.

use std::fmt;
use std::marker::PhantomData;

use serde::de::{DeserializeOwned, IgnoredAny, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};

use super::{DescriptionError, Problem, RigDescription, ValidRig, line_of};

/// A backend's section of a rig description.
pub trait BackendSection: DeserializeOwned {
    /// The section's key in the file.
    const KEY: &'static str;

    /// Problems of a parsed section beyond its syntax (ranges, references between keys), each
    /// with its dotted key.
    fn problems(&self, rig: &RigDescription) -> Vec<Problem>;

    /// Problems of a description without this section (a backend that needs it); none by
    /// default.
    fn missing(_rig: &RigDescription) -> Vec<Problem> {
        Vec::new()
    }
}

/// The check of one backend's section, run with the core's own validation.
pub type SectionCheck = fn(&RigDescription, Option<&str>) -> Vec<Problem>;

/// Every problem of `S`'s section in `rig` (`text`: the file it was read from, for lines).
pub fn check<S: BackendSection>(rig: &RigDescription, text: Option<&str>) -> Vec<Problem> {
    match parse::<S>(rig, text) {
        Ok(Some(s)) => s.problems(rig),
        Ok(None) => S::missing(rig),
        Err(problems) => problems,
    }
}

/// `S`'s section of `rig`, parsed (no checks beyond the syntax); `None` if the file has none.
pub fn parse<S: BackendSection>(
    rig: &RigDescription,
    text: Option<&str>,
) -> Result<Option<S>, Vec<Problem>> {
    let Some(table) = rig.raw_section(S::KEY) else {
        return Ok(None);
    };
    match S::deserialize(toml::Value::Table(table.clone())) {
        Ok(s) => Ok(Some(s)),
        Err(e) => Err(vec![spanned_error::<S>(text).unwrap_or_else(|| Problem {
            key: S::KEY.to_string(),
            message: e.message().to_string(),
        })]),
    }
}

impl ValidRig {
    /// `S`'s section, parsed and checked; `None` if the file has none and the backend does not
    /// need it.
    pub fn section<S: BackendSection>(&self) -> Result<Option<S>, DescriptionError> {
        let text = self.source_text();
        let error = |problems| DescriptionError {
            source_name: self.source_name().to_string(),
            problems,
        };
        match parse::<S>(&self.description, text).map_err(error)? {
            Some(s) => {
                let problems = s.problems(&self.description);
                if problems.is_empty() {
                    Ok(Some(s))
                } else {
                    Err(error(problems))
                }
            }
            None => {
                let problems = S::missing(&self.description);
                if problems.is_empty() {
                    Ok(None)
                } else {
                    Err(error(problems))
                }
            }
        }
    }
}

impl ValidRig {
    /// Replace `S`'s section with `section` (a program setting the twin's slice size, say),
    /// after checking it.
    pub fn set_section<S: BackendSection + Serialize>(
        &mut self,
        section: &S,
    ) -> Result<(), DescriptionError> {
        let source_name = self.source_name().to_string();
        let error = |message: String| DescriptionError {
            source_name: source_name.clone(),
            problems: vec![Problem {
                key: S::KEY.to_string(),
                message,
            }],
        };
        let problems = section.problems(&self.description);
        if !problems.is_empty() {
            return Err(DescriptionError {
                source_name,
                problems,
            });
        }
        let table = toml::Table::try_from(section).map_err(|e| error(e.to_string()))?;
        let Some(slot) = self.description.raw_section_mut(S::KEY) else {
            return Err(error(
                "is not a backend's section of a rig description".into(),
            ));
        };
        *slot = Some(table);
        Ok(())
    }
}

/// The parser's error for `S`'s section with the line it is on, by parsing the file's text
/// again with only that section: the raw table has lost the positions.
fn spanned_error<S: BackendSection>(text: Option<&str>) -> Option<Problem> {
    let text = text?;
    let e = toml::from_str::<OnlySection<S>>(text).err()?;
    Some(Problem {
        key: e
            .span()
            .map(|s| format!("(line {})", line_of(text, s.start)))
            .unwrap_or_else(|| S::KEY.to_string()),
        message: e.message().to_string(),
    })
}

/// A whole description file read for one section only (the other keys are skipped).
struct OnlySection<S>(PhantomData<S>);

impl<'de, S: BackendSection> Deserialize<'de> for OnlySection<S> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Keys<S>(PhantomData<S>);
        impl<'de, S: BackendSection> Visitor<'de> for Keys<S> {
            type Value = OnlySection<S>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "a rig description with a [{}] table", S::KEY)
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                while let Some(key) = map.next_key::<String>()? {
                    if key == S::KEY {
                        map.next_value::<S>()?;
                    } else {
                        map.next_value::<IgnoredAny>()?;
                    }
                }
                Ok(OnlySection(PhantomData))
            }
        }
        d.deserialize_map(Keys(PhantomData))
    }
}
