//! The committed JSON Schema (protocols/protocol.schema.json) is the one the types generate:
//! regenerate it with `cargo run -- protocol schema > protocols/protocol.schema.json`.

#[test]
fn committed_schema_matches_the_types() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("protocol.schema.json");
    let committed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(
        committed,
        biax_protocols::spec::json_schema(),
        "protocol.schema.json is stale: run `cargo run -- protocol schema > protocols/protocol.schema.json`"
    );
    // The schema knows the required specimen fields.
    let text = serde_json::to_string(&committed).unwrap();
    assert!(text.contains("particle_density_kg_per_m3"));
    assert!(text.contains("precompaction_z"));
}
