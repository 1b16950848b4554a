//! The bearer token of a browser's WebSocket, which cannot set an `Authorization` header:
//! it offers the subprotocols `ugv.teleop.v1` and `ugv.bearer.<token as lowercase hex>`
//! (hex, as a subprotocol allows no `=`, `/` or spaces), so the token never travels in the
//! URL, where proxies and logs keep it. The server selects `ugv.teleop.v1`.

use axum::http::HeaderMap;
use axum::http::header::SEC_WEBSOCKET_PROTOCOL;

/// The subprotocol the server selects.
pub const TELEOP_PROTOCOL: &str = "ugv.teleop.v1";

/// The prefix of the subprotocol that carries the token.
const BEARER_PREFIX: &str = "ugv.bearer.";

/// The token offered as a subprotocol, if one was (`None` too for one that is not hex of
/// UTF-8: it authorizes nothing).
pub fn offered_token(headers: &HeaderMap) -> Option<String> {
    let offered = headers.get_all(SEC_WEBSOCKET_PROTOCOL).iter().filter_map(|v| v.to_str().ok());
    let hex =
        offered.flat_map(|v| v.split(',')).find_map(|p| p.trim().strip_prefix(BEARER_PREFIX))?;
    let bytes: Option<Vec<u8>> = (0..hex.len())
        .step_by(2)
        .map(|i| hex.get(i..i + 2).and_then(|b| u8::from_str_radix(b, 16).ok()))
        .collect();
    String::from_utf8(bytes?).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offering(value: &str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(SEC_WEBSOCKET_PROTOCOL, value.parse().unwrap());
        h
    }

    #[test]
    fn the_token_is_read_from_its_subprotocol_and_nothing_else() {
        // "s3cret/=" as the dashboard offers it.
        let h = offering("ugv.teleop.v1, ugv.bearer.7333637265742f3d");
        assert_eq!(offered_token(&h).as_deref(), Some("s3cret/="));
        let h = offering("ugv.teleop.v1, ugv.bearer.7333637265742f3");
        assert_eq!(offered_token(&h), None, "odd length: not hex");
        assert_eq!(offered_token(&offering("ugv.teleop.v1")), None);
        assert_eq!(offered_token(&offering("ugv.bearer.zz")), None, "not hex");
        assert_eq!(offered_token(&offering("ugv.bearer.ff")), None, "not UTF-8");
        assert_eq!(offered_token(&HeaderMap::new()), None);
    }
}
