//! Access control: tokens with roles, and the single operator who holds control of the rig.
//!
//! Anyone who can reach the daemon may press the e-stop; reading needs a viewer token; moving
//! anything needs an operator token *and* holding control (one operator at a time, with an
//! expiry); deleting runs and reading the audit log need an admin token.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use axum::extract::FromRequestParts;
use axum::http::StatusCode;
use axum::http::request::Parts;
use serde::{Deserialize, Serialize};

use crate::config::TokenConfig;
use crate::http_error::ApiError;

pub use crate::role::Role;

/// Who is calling, from their token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Caller {
    /// The token's name.
    pub name: String,
    /// Its role.
    pub role: Role,
}

/// The token table. Secrets are kept as SHA-256 digests and compared in constant time, every
/// entry each time: neither a hash-map probe nor an early-exit comparison tells a client by
/// its timing how much of a guessed token was right.
#[derive(Debug, Default)]
pub struct Tokens {
    entries: Vec<([u8; 32], Caller)>,
}

fn digest(secret: &str) -> [u8; 32] {
    use sha2::Digest;
    sha2::Sha256::digest(secret.as_bytes()).into()
}

impl Tokens {
    /// From the configuration (checked by [`crate::config::DaemonConfig::validate`]: names
    /// and secrets are unique).
    pub fn new(tokens: &[TokenConfig]) -> Self {
        Tokens {
            entries: tokens
                .iter()
                .map(|t| {
                    (
                        digest(&t.token),
                        Caller {
                            name: t.name.clone(),
                            role: t.role,
                        },
                    )
                })
                .collect(),
        }
    }

    /// Who holds this secret.
    pub fn lookup(&self, secret: &str) -> Option<&Caller> {
        use subtle::ConstantTimeEq;
        let wanted = digest(secret);
        let mut found = None;
        for (d, caller) in &self.entries {
            if bool::from(d.ct_eq(&wanted)) {
                found = Some(caller);
            }
        }
        found
    }
}

/// A fresh random token (URL-safe, 32 characters).
pub fn generate_token() -> String {
    use rand::Rng;
    const CHARS: &[u8] = b"ABCDEFGHJKLMNPQRSTUVWXYZabcdefghijkmnopqrstuvwxyz23456789";
    let mut rng = rand::rng();
    (0..32)
        .map(|_| CHARS[rng.random_range(0..CHARS.len())] as char)
        .collect()
}

/// The one endpoint that takes its token in the query: EventSource cannot set headers.
pub const QUERY_TOKEN_PATH: &str = "/api/v1/stream";

/// Where a request's token came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Secret {
    /// None given.
    Missing,
    /// `access_token=` on an endpoint other than [`QUERY_TOKEN_PATH`]: refused, because a
    /// token in a URL ends up in logs, browser history and `Referer` headers.
    QueryNotAllowed,
    /// The secret.
    Given(String),
}

/// The token parameter of a query; the endpoint's own parameters are its handler's.
#[derive(Debug, Deserialize)]
struct TokenQuery {
    access_token: Option<String>,
}

/// The caller's secret from `Authorization: Bearer`, or `access_token=` in the query of
/// `GET /api/v1/stream` (for EventSource).
pub fn secret_of(
    method: &axum::http::Method,
    uri: &axum::http::Uri,
    headers: &axum::http::HeaderMap,
) -> Secret {
    if let Some(h) = headers.get(axum::http::header::AUTHORIZATION) {
        return match h.to_str().ok().and_then(|v| v.strip_prefix("Bearer ")) {
            Some(s) => Secret::Given(s.trim().to_string()),
            None => Secret::Missing,
        };
    }
    // Decoded as any query parameter is (`%2B`, `+`, ...): the dashboard URL-encodes it.
    let in_query = axum::extract::Query::<TokenQuery>::try_from_uri(uri)
        .ok()
        .and_then(|q| q.0.access_token);
    match in_query {
        None => Secret::Missing,
        Some(s) if method == axum::http::Method::GET && uri.path() == QUERY_TOKEN_PATH => {
            Secret::Given(s)
        }
        Some(_) => Secret::QueryNotAllowed,
    }
}

/// The caller a request's token names, if any (for the audit log).
pub fn caller_of(
    tokens: &Tokens,
    method: &axum::http::Method,
    uri: &axum::http::Uri,
    headers: &axum::http::HeaderMap,
) -> Option<Caller> {
    match secret_of(method, uri, headers) {
        Secret::Given(s) => tokens.lookup(&s).cloned(),
        _ => None,
    }
}

/// Something that knows the token table (the app state).
pub trait HasTokens {
    /// The tokens.
    fn tokens(&self) -> &Tokens;
}

/// Extractor: a caller with at least viewer rights (401 without a valid token).
#[derive(Debug, Clone)]
pub struct Viewer(pub Caller);
/// Extractor: a caller with at least operator rights (403 for viewers).
#[derive(Debug, Clone)]
pub struct Operator(pub Caller);
/// Extractor: an admin (403 otherwise).
#[derive(Debug, Clone)]
pub struct Admin(pub Caller);

fn authenticate<S: HasTokens>(parts: &Parts, state: &S, need: Role) -> Result<Caller, ApiError> {
    // Inside a nested router the URI has lost its prefix; the original one has it.
    let uri = parts
        .extensions
        .get::<axum::extract::OriginalUri>()
        .map_or(&parts.uri, |o| &o.0);
    let secret = match secret_of(&parts.method, uri, &parts.headers) {
        Secret::Given(s) => s,
        Secret::Missing => {
            return Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "unauthenticated",
                "this needs a token: send `Authorization: Bearer <token>`",
            ));
        }
        Secret::QueryNotAllowed => {
            return Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "unauthenticated",
                format!(
                    "`access_token` in the query is accepted only by GET {QUERY_TOKEN_PATH} \
                     (EventSource); send `Authorization: Bearer <token>`"
                ),
            ));
        }
    };
    let Some(caller) = state.tokens().lookup(&secret) else {
        return Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthenticated",
            "the token is not known to this daemon",
        ));
    };
    if caller.role < need {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!(
                "{} has the {:?} role; this needs {:?}",
                caller.name, caller.role, need
            )
            .to_lowercase(),
        ));
    }
    Ok(caller.clone())
}

macro_rules! role_extractor {
    ($ty:ident, $role:expr) => {
        impl<S: HasTokens + Send + Sync> FromRequestParts<S> for $ty {
            type Rejection = ApiError;
            async fn from_request_parts(
                parts: &mut Parts,
                state: &S,
            ) -> Result<Self, Self::Rejection> {
                authenticate(parts, state, $role).map($ty)
            }
        }
    };
}
role_extractor!(Viewer, Role::Viewer);
role_extractor!(Operator, Role::Operator);
role_extractor!(Admin, Role::Admin);

/// Who holds control of the rig, until when.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Lease {
    /// The holder's token name.
    pub holder: String,
    /// Seconds left.
    pub expires_in_s: u64,
}

/// The control lease: one operator at a time.
#[derive(Debug, Default)]
pub struct ControlLease {
    inner: Mutex<Option<(String, Instant)>>,
}

impl ControlLease {
    fn lock(&self) -> std::sync::MutexGuard<'_, Option<(String, Instant)>> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The current holder, if the lease has not expired.
    pub fn current(&self) -> Option<Lease> {
        let now = Instant::now();
        self.lock()
            .as_ref()
            .filter(|(_, until)| *until > now)
            .map(|(h, until)| Lease {
                holder: h.clone(),
                expires_in_s: until.duration_since(now).as_secs(),
            })
    }

    /// Take (or renew) control; 409 naming the holder if someone else has it.
    pub fn take(&self, who: &str, ttl: Duration) -> Result<Lease, ApiError> {
        let now = Instant::now();
        let mut g = self.lock();
        if let Some((holder, until)) = g.as_ref()
            && *until > now
            && holder != who
        {
            {
                return Err(ApiError::new(
                    StatusCode::CONFLICT,
                    "control_held",
                    format!(
                        "control is held by {holder} for another {} s",
                        until.duration_since(now).as_secs()
                    ),
                ));
            }
        }
        *g = Some((who.to_string(), now + ttl));
        Ok(Lease {
            holder: who.to_string(),
            expires_in_s: ttl.as_secs(),
        })
    }

    /// Give control back (the holder, or an admin).
    pub fn release(&self, caller: &Caller) -> Result<(), ApiError> {
        let mut g = self.lock();
        match g.as_ref() {
            Some((holder, until))
                if *until > Instant::now()
                    && holder != &caller.name
                    && caller.role < Role::Admin =>
            {
                Err(ApiError::new(
                    StatusCode::CONFLICT,
                    "control_held",
                    format!("control is held by {holder}; only they or an admin can release it"),
                ))
            }
            _ => {
                *g = None;
                Ok(())
            }
        }
    }

    /// Check that `caller` holds control (for anything that moves).
    pub fn require(&self, caller: &Caller) -> Result<(), ApiError> {
        match self.current() {
            Some(l) if l.holder == caller.name => Ok(()),
            Some(l) => Err(ApiError::new(
                StatusCode::CONFLICT,
                "control_held",
                format!(
                    "control is held by {} for another {} s",
                    l.holder, l.expires_in_s
                ),
            )),
            None => Err(ApiError::new(
                StatusCode::CONFLICT,
                "control_not_held",
                "nobody has control of the rig: take control first (the Take control button, or POST /api/v1/rig/control)",
            )),
        }
    }
}
