//! The one error envelope, `{ "error": { "code", "message", "field"?, "details"? } }`, and a
//! JSON body extractor whose rejections use it (unknown fields, bad types, too large).

use axum::Json;
use axum::extract::rejection::JsonRejection;
use axum::extract::{FromRequest, Request};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;
use serde_json::{Value, json};

use crate::control::ControlError;

/// The error envelope, as documented in the OpenAPI description.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct ErrorEnvelope {
    /// The error.
    pub error: ErrorDetail,
}

/// The body of the error envelope.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// A stable machine-readable code.
    pub code: String,
    /// What was wrong and what to do.
    pub message: String,
    /// The offending field.
    pub field: Option<String>,
    /// More structure (every validation problem).
    #[schema(value_type = Option<Value>)]
    pub details: Option<serde_json::Value>,
}

/// An API error.
#[derive(Debug, Clone)]
pub struct ApiError {
    /// The HTTP status.
    pub status: StatusCode,
    /// A stable machine-readable code.
    pub code: &'static str,
    /// For people: what was wrong and what to do.
    pub message: String,
    /// The offending field, if one.
    pub field: Option<String>,
    /// More structure (every validation problem, ...).
    pub details: Option<Value>,
}

impl ApiError {
    /// A new error.
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
            field: None,
            details: None,
        }
    }

    /// Name the field.
    pub fn field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    /// Attach details.
    pub fn details(mut self, details: Value) -> Self {
        self.details = Some(details);
        self
    }

    /// 404.
    pub fn not_found(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    /// 400.
    pub fn bad_request(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::BAD_REQUEST, "bad_request", message)
    }

    /// 500, for failures of the daemon itself.
    pub fn internal(message: impl Into<String>) -> Self {
        ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut e = json!({ "code": self.code, "message": self.message });
        if let Some(f) = self.field {
            e["field"] = json!(f);
        }
        if let Some(d) = self.details {
            e["details"] = d;
        }
        (self.status, Json(json!({ "error": e }))).into_response()
    }
}

impl From<ControlError> for ApiError {
    fn from(e: ControlError) -> Self {
        match e {
            ControlError::Conflict(m) => ApiError::new(StatusCode::CONFLICT, "conflict", m),
            ControlError::NotFound(m) => ApiError::not_found(m),
            ControlError::Rig { kind, message } => rig_error(kind, message),
            ControlError::Unavailable => ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "rig_not_ready",
                "the control loop is not running",
            ),
        }
    }
}

impl From<crate::store::StoreError> for ApiError {
    /// The store error's kind picks the status: 404 for a missing run, 409 for one whose
    /// state forbids the operation, 400 for a bad argument, 503 only when the store cannot
    /// serve now, 500 for damaged or unencodable data.
    fn from(e: crate::store::StoreError) -> Self {
        use crate::store::StoreErrorKind;
        match (e.kind(), e) {
            (_, crate::store::StoreError::NotFound(run)) => {
                ApiError::not_found(format!("run {} does not exist", run.0))
            }
            (StoreErrorKind::NotFound, other) => ApiError::not_found(other.to_string()),
            (StoreErrorKind::Conflict, other) => {
                ApiError::new(StatusCode::CONFLICT, "conflict", other.to_string())
            }
            (StoreErrorKind::InvalidInput, other) => ApiError::bad_request(other.to_string()),
            (StoreErrorKind::Unavailable, other) => ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "store_unavailable",
                format!("the run store failed: {other}"),
            ),
            (StoreErrorKind::Internal, other) => ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "store_data",
                format!("the run store's data cannot be served: {other}"),
            ),
        }
    }
}

/// `value` as JSON, or a 500 naming `what`: a document that cannot be encoded is a failure to
/// report, never a `null` to store or answer in its place.
pub fn to_json<T: serde::Serialize + ?Sized>(what: &str, value: &T) -> Result<Value, ApiError> {
    serde_json::to_value(value)
        .map_err(|e| ApiError::internal(format!("{what} cannot be encoded as JSON: {e}")))
}

/// A JSON body; rejections become the error envelope with the right status (400 syntax or
/// unknown field, 413 too large, 415 not JSON, 422 wrong shape).
#[derive(Debug, Clone)]
pub struct ApiJson<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        match Json::<Value>::from_request(req, state).await {
            Ok(Json(v)) if v.is_object() => serde_json::from_value(v)
                .map(ApiJson)
                .map_err(|e| ApiError::bad_request(format!("invalid body: {e}"))),
            Ok(Json(_)) => Err(ApiError::bad_request("the body must be a JSON object")),
            Err(rej) => Err(json_rejection(rej)),
        }
    }
}

fn json_rejection(rej: JsonRejection) -> ApiError {
    let status = rej.status();
    let code = match status {
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UNPROCESSABLE_ENTITY => "invalid_body",
        _ => "bad_request",
    };
    let status = if status == StatusCode::UNPROCESSABLE_ENTITY {
        StatusCode::BAD_REQUEST
    } else {
        status
    };
    ApiError::new(status, code, rej.body_text())
}

/// A JSON body that may be absent (empty body → the default), parsed strictly.
pub async fn optional_json<T: DeserializeOwned + Default>(
    req: Request,
    limit: usize,
) -> Result<T, ApiError> {
    let text = body_text(req, limit).await?;
    if text.trim().is_empty() || text.trim() == "null" {
        return Ok(T::default());
    }
    parse_object(&text)
}

/// Parse a JSON object (not an array: serde would otherwise read a struct from a list).
pub fn parse_object<T: DeserializeOwned>(text: &str) -> Result<T, ApiError> {
    let v: Value = serde_json::from_str(text)
        .map_err(|e| ApiError::bad_request(format!("invalid JSON body: {e}")))?;
    if !v.is_object() {
        return Err(ApiError::bad_request("the body must be a JSON object"));
    }
    serde_json::from_value(v).map_err(|e| ApiError::bad_request(format!("invalid body: {e}")))
}

/// Read a body as bytes within the limit (for protocols, which carry their own parser).
pub async fn body_text(req: Request, limit: usize) -> Result<String, ApiError> {
    let bytes = axum::body::to_bytes(req.into_body(), limit)
        .await
        .map_err(|_| {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload_too_large",
                format!("the body exceeds {limit} bytes"),
            )
        })?;
    String::from_utf8(bytes.to_vec())
        .map_err(|_| ApiError::bad_request("the body is not UTF-8 text"))
}

/// A refusal or failure of the rig, by its kind: a dead or garbled link is 503 (the rig is
/// unreachable: try again once it answers), a drive in fault 409 (the rig's state forbids it:
/// reset first), a command the rig refused (a limit, a malformed command, an e-stopped rig,
/// a device's "no") 422.
pub fn rig_error(kind: biax_rig::ErrorKind, message: String) -> ApiError {
    use biax_rig::ErrorKind;
    match kind {
        ErrorKind::Timeout | ErrorKind::Disconnected | ErrorKind::Garbled => {
            ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "rig_unreachable", message)
        }
        ErrorKind::Fault => ApiError::new(StatusCode::CONFLICT, "rig_fault", message),
        _ => ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "rig_refused", message),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A document serde cannot encode (here a map with non-string keys) is a 500 naming
    /// it, never a `null` in its place. The API's own documents (protocols, rig description,
    /// run records) encode by construction, so this path is reached only by a defect.
    #[test]
    fn a_document_that_cannot_be_encoded_is_an_error_naming_it() {
        let map: std::collections::BTreeMap<(u8, u8), u8> = [((1, 2), 3)].into();
        let e = to_json("the test map", &map).unwrap_err();
        assert_eq!(e.status, StatusCode::INTERNAL_SERVER_ERROR);
        assert!(e.message.contains("the test map"), "{}", e.message);
    }

    /// The store error's kind is the status: a conflict with the run's state is 409, a bad
    /// argument 400, a failing store 503, damaged data 500.
    #[test]
    fn store_errors_keep_their_kind() {
        use crate::store::{RunId, RunState, StoreError};
        let status = |e: StoreError| ApiError::from(e).status;
        assert_eq!(
            status(StoreError::NotFound(RunId(1))),
            StatusCode::NOT_FOUND
        );
        assert_eq!(
            status(StoreError::AlreadyDeleted(RunId(1))),
            StatusCode::CONFLICT
        );
        let running = StoreError::InvalidState {
            run: RunId(1),
            state: RunState::Running,
            action: "delete it".into(),
        };
        assert_eq!(status(running), StatusCode::CONFLICT);
        assert_eq!(
            status(StoreError::InvalidArgument("every = 0".into())),
            StatusCode::BAD_REQUEST
        );
        let full = StoreError::QueueFull {
            run: RunId(1),
            capacity: 8,
        };
        assert_eq!(status(full), StatusCode::SERVICE_UNAVAILABLE);
        let corrupt = StoreError::Corrupt {
            run: RunId(1),
            detail: "batch 3".into(),
        };
        assert_eq!(status(corrupt), StatusCode::INTERNAL_SERVER_ERROR);
    }
}
