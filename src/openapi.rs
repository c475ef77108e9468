//! The OpenAPI 3 description of the API, generated from the handlers' annotations (utoipa)
//! and served at `/api/v1/openapi.json`.

use utoipa::Modify;
use utoipa::OpenApi;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};

use crate::api;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "biax",
        description = "Control and acquisition of a true biaxial shear tester, with a DEM digital twin. Send `Authorization: Bearer <token>`; the e-stop needs none.",
    ),
    paths(
        api::rig::get_rig, api::rig::estop, api::rig::reset, api::rig::jog, api::rig::stop, api::rig::tare,
        api::rig::take_control, api::rig::release_control, api::rig::get_control,
        api::runs::create, api::runs::new_specimen, api::runs::list, api::runs::get_one, api::runs::pause, api::runs::resume,
        api::runs::abort, api::runs::samples, api::runs::events, api::runs::delete,
        api::protocols::list, api::protocols::save, api::protocols::validate, api::protocols::dry_run,
        api::protocols::schema,
        api::analysis::analysis,
        api::stream::stream,
        api::admin::healthz, api::admin::metrics, api::admin::audit, openapi_json,
    ),
    components(schemas(
        api::error::ErrorEnvelope, api::error::ErrorDetail, api::rig::JogBody, api::rig::TareBody,
        api::rig::ControlBody, api::runs::RunStateParam, api::runs::FormatParam,
    )),
    modifiers(&TokenAuth),
)]
struct ApiDoc;

struct TokenAuth;

impl Modify for TokenAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "token",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// `GET /api/v1/openapi.json`: this document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "admin", responses((status = 200, description = "The OpenAPI 3 description", body = Object)))]
pub async fn openapi_json() -> axum::Json<serde_json::Value> {
    axum::Json(document())
}

/// The OpenAPI document as JSON. The protocol request bodies carry the protocol language's
/// own JSON Schema (generated from its types by schemars), moved into `components/schemas`
/// with `Protocol` prefixed to its definitions.
pub fn document() -> serde_json::Value {
    let mut doc = ApiDoc::openapi();
    doc.info.version = env!("CARGO_PKG_VERSION").to_string();
    let mut v = serde_json::to_value(doc).unwrap_or_default();
    let mut protocol = biax_protocols::spec::json_schema();
    let defs = protocol.as_object_mut().and_then(|o| {
        o.remove("$schema");
        o.remove("$defs")
    });
    rewrite_refs(&mut protocol);
    let Some(schemas) = v
        .pointer_mut("/components/schemas")
        .and_then(|s| s.as_object_mut())
    else {
        return v;
    };
    if let Some(serde_json::Value::Object(defs)) = defs {
        for (name, mut def) in defs {
            rewrite_refs(&mut def);
            schemas.insert(format!("Protocol{name}"), def);
        }
    }
    schemas.insert("Protocol".into(), protocol);
    if let Some(paths) = v.get_mut("paths").and_then(|p| p.as_object_mut()) {
        for item in paths.values_mut() {
            for op in item
                .as_object_mut()
                .into_iter()
                .flat_map(|o| o.values_mut())
            {
                let is_protocol = op
                    .pointer("/requestBody/description")
                    .and_then(|d| d.as_str())
                    .is_some_and(|d| d.starts_with("A protocol"));
                if let (true, Some(s)) = (
                    is_protocol,
                    op.pointer_mut("/requestBody/content/application~1json/schema"),
                ) {
                    *s = serde_json::json!({ "$ref": "#/components/schemas/Protocol" });
                }
            }
        }
    }
    v
}

fn rewrite_refs(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(o) => {
            for (k, x) in o.iter_mut() {
                if k == "$ref" {
                    if let Some(name) = x.as_str().and_then(|s| s.strip_prefix("#/$defs/")) {
                        *x = serde_json::Value::String(format!(
                            "#/components/schemas/Protocol{name}"
                        ));
                    }
                } else {
                    rewrite_refs(x);
                }
            }
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(rewrite_refs),
        _ => {}
    }
}
