//! The dashboard: static files from `web/`, embedded in the binary (read from disk in debug
//! builds, so editing them needs no rebuild), served at `/`.

use axum::http::{StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use rust_embed::Embed;

#[derive(Embed)]
#[folder = "web/"]
#[include = "index.html"]
#[include = "app.js"]
#[include = "style.css"]
#[include = "node_modules/uplot/dist/uPlot.iife.min.js"]
#[include = "node_modules/uplot/dist/uPlot.min.css"]
struct Assets;

/// Serve a dashboard file (`/` is `index.html`; `/vendor/...` maps to uPlot's dist files).
pub async fn serve(uri: Uri) -> Response {
    let path = uri.path().trim_start_matches('/');
    let path = match path {
        "" => "index.html",
        "vendor/uPlot.iife.min.js" => "node_modules/uplot/dist/uPlot.iife.min.js",
        "vendor/uPlot.min.css" => "node_modules/uplot/dist/uPlot.min.css",
        p => p,
    };
    match Assets::get(path) {
        Some(f) => (
            [
                (header::CONTENT_TYPE, f.metadata.mimetype().to_string()),
                (header::CACHE_CONTROL, "no-cache".to_string()),
            ],
            f.data.into_owned(),
        )
            .into_response(),
        None => crate::http_error::ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no such resource: /{path}"),
        )
        .into_response(),
    }
}
