//! Assertions on validation errors, shared by the limit tests.
#![allow(dead_code)]

use biax_protocols::plan::{RigContext, ValidationErrors, parse_and_validate};

/// The errors of a protocol that must be refused.
pub fn errors(json: &str) -> ValidationErrors {
    match parse_and_validate(json, &RigContext::from_rig(&super::rig())) {
        Ok(_) => panic!("accepted an invalid protocol"),
        Err(e) => e,
    }
}

/// The protocol is refused with an error at `path` whose message contains `contains`.
pub fn assert_error(json: &str, path: &str, contains: &str) {
    let e = errors(json);
    assert!(
        e.0.iter()
            .any(|x| x.path == path && x.message.contains(contains)),
        "expected `{path}` with `{contains}`, got:\n{e}"
    );
}
