//! The browser door: what keeps a web page the operator happens to have open from driving
//! the rover through the API on `127.0.0.1:8080`. Checked on every request, before routing:
//!
//! - **Host** must be an IP literal, `localhost`, or a name in `http.allowed_hosts`: a
//!   DNS-rebinding page reaches us under its own host name and is refused (421).
//! - **Origin**, when a browser sends one (it does on every cross-origin POST and on every
//!   WebSocket), must be our own origin (the same host and port as Host) or one in
//!   `http.allowed_origins`; otherwise mutating requests and WebSocket upgrades are refused
//!   (403). `Origin: null` (sandboxed frames, files) is never allowed.
//! - **Content type**: a mutating request must say `Content-Type: application/json` or carry
//!   an `X-UGV-Client` header. Neither can be sent cross-site without a CORS preflight, which
//!   we never grant to a foreign origin, so no "simple" request (a form POST, a `no-cors`
//!   fetch) reaches a handler. `POST /v1/estop` is exempt: stopping is always welcome.
//!
//! Scripts and curl send no Origin and pass with the content type.

use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::http::error::ApiError;

/// The header a non-browser client may send instead of a JSON content type.
pub const CLIENT_HEADER: &str = "x-ugv-client";

/// The allowed hosts and origins.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Guard {
    /// Host names (without port) allowed besides IP literals and `localhost`.
    pub hosts: Vec<String>,
    /// Origins (`scheme://host[:port]`) allowed besides our own.
    pub origins: Vec<String>,
    /// Every origin allowed (`http.cors_any_origin`: only sensible with a token).
    pub any_origin: bool,
}

/// The host part of a `Host` header value (`[::1]:8080` → `[::1]`, `a.b:80` → `a.b`).
fn host_name(host: &str) -> &str {
    if host.starts_with('[') {
        return host.find(']').map_or(host, |end| &host[..=end]);
    }
    host.rsplit_once(':').map_or(host, |(name, _)| name)
}

fn ip_literal(name: &str) -> bool {
    name.trim_start_matches('[').trim_end_matches(']').parse::<std::net::IpAddr>().is_ok()
}

/// The methods a route of ours mutates with. Any other method (TRACE, CONNECT, an
/// extension) goes on to routing, which answers 405 with `Allow`.
fn mutating(method: &Method) -> bool {
    matches!(*method, Method::POST | Method::PUT | Method::PATCH | Method::DELETE)
}

fn forbidden(status: StatusCode, error: &'static str, detail: String) -> ApiError {
    ApiError::new(status, error, detail)
}

impl Guard {
    /// Whether a request with `method`, `path` and `headers` may reach the API.
    pub fn check(&self, method: &Method, path: &str, headers: &HeaderMap) -> Result<(), ApiError> {
        let text = |name: header::HeaderName| headers.get(name).and_then(|v| v.to_str().ok());
        let host = text(header::HOST).unwrap_or("");
        let name = host_name(host);
        let known = ip_literal(name)
            || name.eq_ignore_ascii_case("localhost")
            || self.hosts.iter().any(|h| h.eq_ignore_ascii_case(name));
        if !known {
            return Err(forbidden(
                StatusCode::MISDIRECTED_REQUEST,
                "unknown_host",
                format!(
                    "Host {host:?} is not an IP address, localhost or one of http.allowed_hosts"
                ),
            ));
        }
        let upgrade = text(header::UPGRADE).is_some_and(|u| u.eq_ignore_ascii_case("websocket"));
        if !(mutating(method) || upgrade) {
            return Ok(());
        }
        if let Some(origin) = text(header::ORIGIN) {
            let ours = ["http://", "https://"]
                .iter()
                .any(|scheme| origin.eq_ignore_ascii_case(&format!("{scheme}{host}")));
            let allowed =
                self.any_origin || self.origins.iter().any(|o| o.eq_ignore_ascii_case(origin));
            if !(ours || allowed) {
                return Err(forbidden(
                    StatusCode::FORBIDDEN,
                    "forbidden_origin",
                    format!("Origin {origin:?} is neither this server nor in http.allowed_origins"),
                ));
            }
        }
        let json = text(header::CONTENT_TYPE).is_some_and(|v| {
            v.split(';').next().is_some_and(|m| m.trim().eq_ignore_ascii_case("application/json"))
        });
        if mutating(method) && !json && !headers.contains_key(CLIENT_HEADER) && path != "/v1/estop"
        {
            return Err(forbidden(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                format!(
                    "{method} {path} needs `Content-Type: application/json` or an \
                     `{CLIENT_HEADER}` header (so no cross-site form can send it)"
                ),
            ));
        }
        Ok(())
    }
}

/// The axum middleware around [`Guard::check`].
pub async fn guard(
    State(g): State<std::sync::Arc<Guard>>,
    request: Request,
    next: Next,
) -> Response {
    match g.check(request.method(), request.uri().path(), request.headers()) {
        Ok(()) => next.run(request).await,
        Err(e) => {
            tracing::warn!(
                method = %request.method(),
                path = request.uri().path(),
                error = e.body.error,
                "refused at the browser door"
            );
            e.into_response()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, v.parse().expect("header value"));
        }
        h
    }

    fn code(r: Result<(), ApiError>) -> Option<&'static str> {
        r.err().map(|e| e.body.error)
    }

    #[test]
    fn hosts_must_be_ip_literals_localhost_or_configured() {
        let g = Guard { hosts: vec!["rover1.local".into()], ..Guard::default() };
        for host in
            ["127.0.0.1:8080", "[::1]:8080", "localhost:8080", "10.0.0.7", "ROVER1.local:80"]
        {
            assert_eq!(
                code(g.check(&Method::GET, "/v1/state", &headers(&[("host", host)]))),
                None,
                "{host}"
            );
        }
        for host in ["evil.example:8080", "", "127.0.0.1.evil.example"] {
            assert_eq!(
                code(g.check(&Method::GET, "/v1/state", &headers(&[("host", host)]))),
                Some("unknown_host"),
                "{host}"
            );
        }
    }

    #[test]
    fn cross_origin_mutations_and_websockets_are_refused() {
        let g = Guard { origins: vec!["http://dash.example:3000".into()], ..Guard::default() };
        let h = |origin: &'static str| {
            headers(&[
                ("host", "127.0.0.1:8080"),
                ("origin", origin),
                ("content-type", "application/json"),
            ])
        };
        let post = |origin| code(g.check(&Method::POST, "/v1/arm", &h(origin)));
        assert_eq!(post("http://127.0.0.1:8080"), None, "same origin");
        assert_eq!(post("http://dash.example:3000"), None, "allowed");
        assert_eq!(post("http://evil.example"), Some("forbidden_origin"));
        assert_eq!(post("null"), Some("forbidden_origin"));
        assert_eq!(post("http://127.0.0.1:9999"), Some("forbidden_origin"), "another port");
        let ws = headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://evil.example"),
            ("upgrade", "websocket"),
        ]);
        assert_eq!(code(g.check(&Method::GET, "/v1/teleop", &ws)), Some("forbidden_origin"));
        // Reads carry no risk: a foreign origin may GET (CORS still hides the answer).
        let read = headers(&[("host", "127.0.0.1:8080"), ("origin", "http://evil.example")]);
        assert_eq!(code(g.check(&Method::GET, "/v1/state", &read)), None);
    }

    #[test]
    fn mutations_need_json_or_the_client_header_except_estop() {
        let g = Guard::default();
        let check = |pairs: &[(&'static str, &str)], path| {
            let mut all = vec![("host", "127.0.0.1:8080")];
            all.extend_from_slice(pairs);
            code(g.check(&Method::POST, path, &headers(&all)))
        };
        assert_eq!(check(&[], "/v1/arm"), Some("unsupported_media_type"));
        assert_eq!(
            check(&[("content-type", "text/plain")], "/v1/arm"),
            Some("unsupported_media_type")
        );
        assert_eq!(
            check(&[("content-type", "application/x-www-form-urlencoded")], "/v1/reset"),
            Some("unsupported_media_type")
        );
        assert_eq!(check(&[("content-type", "application/json; charset=utf-8")], "/v1/arm"), None);
        assert_eq!(check(&[("x-ugv-client", "script")], "/v1/arm"), None);
        assert_eq!(check(&[], "/v1/estop"), None, "stopping is always welcome");
        // Methods no route mutates with pass on to routing (405 with Allow there).
        let bare = headers(&[("host", "127.0.0.1:8080")]);
        for method in [Method::TRACE, Method::CONNECT, Method::from_bytes(b"PROPFIND").unwrap()] {
            assert_eq!(code(g.check(&method, "/v1/arm", &bare)), None, "{method}");
        }
    }
}
