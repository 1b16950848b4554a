//! Errors on the wire: JSON `{error, detail, field}` (HTTP, Zenoh `errors`). The detail
//! states what was wrong; each adapter adds how its users clear it ([`ServiceError::remedy`]).
//! A detail that quotes its input is cut at [`MAX_DETAIL_BYTES`] before it is logged or
//! echoed, so a huge rejected payload never becomes a huge log line or answer.

use serde::Serialize;

use crate::service::ServiceError;

/// The body of every error response.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// A stable machine-readable code, e.g. `invalid_request`.
    pub error: &'static str,
    /// What was wrong, for a person.
    pub detail: String,
    /// The offending field (`points[3].x_m`), or null.
    pub field: Option<String>,
}

/// The longest detail (and field) logged or echoed, bytes.
pub const MAX_DETAIL_BYTES: usize = 300;

/// `text` cut at a character boundary within `max` bytes, saying how long it was.
pub fn cut_to(text: &mut String, max: usize) {
    if text.len() <= max {
        return;
    }
    let end = (0..=max).rev().find(|&i| text.is_char_boundary(i)).unwrap_or(0);
    let total = text.len();
    text.truncate(end);
    text.push_str(&format!("… ({total} bytes)"));
}

impl ErrorBody {
    /// This body with its detail and field cut to [`MAX_DETAIL_BYTES`].
    pub fn truncated(mut self) -> Self {
        cut_to(&mut self.detail, MAX_DETAIL_BYTES);
        if let Some(field) = &mut self.field {
            cut_to(field, MAX_DETAIL_BYTES);
        }
        self
    }
}

impl From<&ServiceError> for ErrorBody {
    fn from(e: &ServiceError) -> Self {
        ErrorBody { error: e.code(), detail: e.to_string(), field: e.field().map(Into::into) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_details_are_cut_at_a_character_boundary_and_say_their_length() {
        let body = |detail: String| ErrorBody { error: "x", detail, field: None }.truncated();
        assert_eq!(body("short".into()).detail, "short");
        let long = body("é".repeat(1000)).detail;
        assert!(long.starts_with("éé") && long.ends_with("… (2000 bytes)"), "{long}");
        assert!(long.len() <= MAX_DETAIL_BYTES + 20, "{}", long.len());
        let exact = body("a".repeat(MAX_DETAIL_BYTES)).detail;
        assert_eq!(exact.len(), MAX_DETAIL_BYTES, "at the limit nothing is cut");
    }
}
