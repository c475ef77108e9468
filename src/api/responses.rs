//! The error responses that the API's operations share, each written once for the OpenAPI
//! description; an operation lists the ones it can answer beside its own success response
//! (and any error it describes in its own words).

use utoipa::IntoResponses;

use crate::http_error::ErrorEnvelope;

/// 401 and 403: every operation that needs a token.
#[derive(Debug, IntoResponses)]
pub enum AuthErrors {
    /// No token, or an unknown one.
    #[response(status = 401, description = "No token, or an unknown one")]
    Unauthenticated(ErrorEnvelope),
    /// The token's role is not enough.
    #[response(status = 403, description = "The token's role is not enough")]
    Forbidden(ErrorEnvelope),
}

/// 401 alone, for operations that describe their 403 themselves.
#[derive(Debug, IntoResponses)]
#[response(status = 401, description = "No token, or an unknown one")]
pub struct Unauthenticated(pub ErrorEnvelope);

/// 400: the request's JSON, fields or query.
#[derive(Debug, IntoResponses)]
#[response(
    status = 400,
    description = "Bad input: malformed JSON, unknown field, bad query"
)]
pub struct BadInput(pub ErrorEnvelope);

/// 404: a run id that names no run.
#[derive(Debug, IntoResponses)]
#[response(status = 404, description = "No such run")]
pub struct NoSuchRun(pub ErrorEnvelope);

/// 409: the rig's or the run's state refuses the request.
#[derive(Debug, IntoResponses)]
#[response(
    status = 409,
    description = "Conflict: control held by someone else or not taken, run not active"
)]
pub struct Conflict(pub ErrorEnvelope);

/// 413 and 415: a JSON body too large, or not JSON.
#[derive(Debug, IntoResponses)]
pub enum BodyErrors {
    /// Body too large.
    #[response(status = 413, description = "Body too large")]
    TooLarge(ErrorEnvelope),
    /// Not JSON.
    #[response(status = 415, description = "Not JSON")]
    NotJson(ErrorEnvelope),
}

/// 422: understood, but against the rig's limits.
#[derive(Debug, IntoResponses)]
#[response(
    status = 422,
    description = "Understood but refused: the protocol or command violates the rig's limits"
)]
pub struct Refused(pub ErrorEnvelope);

/// 503: the rig or the store cannot serve now.
#[derive(Debug, IntoResponses)]
#[response(status = 503, description = "Rig not ready or store unavailable")]
pub struct Unavailable(pub ErrorEnvelope);
