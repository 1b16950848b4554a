//! Errors on the wire: JSON `{error, detail, field}` (HTTP, Zenoh `errors`). The detail
//! states what was wrong; each adapter adds how its users clear it ([`ServiceError::remedy`]).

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

impl From<&ServiceError> for ErrorBody {
    fn from(e: &ServiceError) -> Self {
        ErrorBody { error: e.code(), detail: e.to_string(), field: e.field().map(Into::into) }
    }
}
