//! The page's files (`server/dashboard/`: the HTML, its script and style, and the vendored chart
//! library), embedded in the binary by rust-embed — in debug builds too (`debug-embed`), so a test
//! serves exactly what a release would and the page works offline with no build step.

use axum::Router;
use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use rust_embed::Embed;

use super::{ApiError, Dashboard};

#[derive(Embed)]
#[folder = "dashboard/"]
struct Files;

/// `/` (the page) and `/assets/{path}` (its files).
pub(super) fn routes() -> Router<Dashboard> {
    Router::new().route("/", get(|headers: HeaderMap| async move { file("index.html", &headers) })).route(
        "/assets/{*path}",
        get(|Path(path): Path<String>, headers: HeaderMap| async move { file(&path, &headers) }),
    )
}

/// The content type of a file by its extension (only the kinds the page uses).
fn content_type(path: &str) -> &'static str {
    match path.rsplit_once('.').map(|(_, ext)| ext) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        _ => "text/plain; charset=utf-8",
    }
}

/// One embedded file with its type, a strong ETag (its SHA-256) and a 304 when the browser has it.
fn file(path: &str, headers: &HeaderMap) -> Response {
    let Some(found) = Files::get(path) else {
        return ApiError {
            status: StatusCode::NOT_FOUND,
            code: "NOT_FOUND",
            message: format!("no file {path}"),
        }
        .into_response();
    };
    let etag = format!("\"{}\"", hex(&found.metadata.sha256_hash()));
    let fresh = headers.get(header::IF_NONE_MATCH).is_some_and(|v| v.as_bytes() == etag.as_bytes());
    let mut response = if fresh {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        found.data.into_owned().into_response()
    };
    let h = response.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type(path)));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    // The page loads only its own files and talks only to its own origin; inline script is never
    // needed, so a label that slipped through as markup still could not run.
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'",
        ),
    );
    if let Ok(v) = HeaderValue::from_str(&etag) {
        h.insert(header::ETAG, v);
    }
    response
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_and_its_library_are_embedded() {
        for path in
            ["index.html", "app.js", "style.css", "vendor/echarts/echarts.min.js", "vendor/echarts/LICENSE"]
        {
            assert!(Files::get(path).is_some(), "{path} is not embedded");
        }
        assert_eq!(content_type("app.js"), "text/javascript; charset=utf-8");
        assert_eq!(content_type("index.html"), "text/html; charset=utf-8");
    }

    #[test]
    fn an_unknown_file_is_404_and_a_known_etag_304() {
        let none = HeaderMap::new();
        assert_eq!(file("nope.js", &none).status(), StatusCode::NOT_FOUND);
        let first = file("app.js", &none);
        assert_eq!(first.status(), StatusCode::OK);
        let etag = first.headers()[header::ETAG].clone();
        let mut again = HeaderMap::new();
        again.insert(header::IF_NONE_MATCH, etag);
        assert_eq!(file("app.js", &again).status(), StatusCode::NOT_MODIFIED);
    }
}
