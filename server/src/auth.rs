//! The optional bearer-token check: an interceptor in front of `TuningService` that answers
//! `UNAUTHENTICATED` unless the call carries `authorization: Bearer <token>`.
//!
//! Health checking and reflection stay open so that load balancers and grpcurl need no secret.

use std::fmt;
use std::sync::Arc;

use subtle::ConstantTimeEq;
use tonic::service::Interceptor;
use tonic::{Request, Status};

/// The interceptor; with no token configured every call passes.
#[derive(Clone, Default)]
pub struct BearerAuth {
    expected: Option<Arc<[u8]>>,
}

/// A token that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TokenError {
    /// An empty token would accept `Bearer ` with nothing after it.
    #[error("the bearer token is empty")]
    Empty,
    /// Only printable ASCII without spaces can travel in an HTTP/2 header unchanged.
    #[error("the bearer token has a character that is not printable ASCII at byte {index}")]
    BadCharacter {
        /// Byte offset of the first bad character.
        index: usize,
    },
}

impl BearerAuth {
    /// Requires `token` on every call; `None` disables the check.
    pub fn new(token: Option<&str>) -> Result<Self, TokenError> {
        let Some(token) = token else { return Ok(Self::default()) };
        if token.is_empty() {
            return Err(TokenError::Empty);
        }
        if let Some(index) = token.bytes().position(|b| !b.is_ascii_graphic()) {
            return Err(TokenError::BadCharacter { index });
        }
        Ok(Self { expected: Some(Arc::from(token.as_bytes())) })
    }

    /// Whether a token is required.
    pub fn is_enabled(&self) -> bool {
        self.expected.is_some()
    }
}

impl fmt::Debug for BearerAuth {
    // Never print the secret itself.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("BearerAuth").field("enabled", &self.is_enabled()).finish()
    }
}

impl BearerAuth {
    /// Checks an `authorization` header's value (`None`: absent): `Ok` when it is `Bearer <token>`
    /// with the configured token or no token is required, else why not. The gRPC interceptor and
    /// the dashboard's API both ask here.
    pub fn check(&self, header: Option<&[u8]>) -> Result<(), &'static str> {
        let Some(expected) = &self.expected else { return Ok(()) };
        let header = header.ok_or("missing authorization metadata (Bearer token)")?;
        let presented =
            header.strip_prefix(b"Bearer ").ok_or("authorization metadata is not a Bearer token")?;
        // subtle's comparison takes the same time wherever a guess differs (only the length, which
        // is no secret worth a timing channel, ends it early).
        if bool::from(presented.ct_eq(expected)) { Ok(()) } else { Err("wrong bearer token") }
    }
}

impl Interceptor for BearerAuth {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let header = request.metadata().get("authorization").map(|v| v.as_bytes());
        self.check(header).map_err(Status::unauthenticated)?;
        Ok(request)
    }
}

#[cfg(test)]
mod tests {
    use tonic::Code;
    use tonic::metadata::MetadataValue;

    use super::*;

    fn call(auth: &mut BearerAuth, header: Option<&'static str>) -> Result<(), Code> {
        let mut request = Request::new(());
        if let Some(h) = header {
            request.metadata_mut().insert("authorization", MetadataValue::from_static(h));
        }
        auth.call(request).map(|_| ()).map_err(|s| s.code())
    }

    #[test]
    fn disabled_lets_everything_through() {
        let mut auth = BearerAuth::new(None).expect("no token is fine");
        assert!(!auth.is_enabled());
        assert_eq!(call(&mut auth, None), Ok(()));
        assert_eq!(call(&mut auth, Some("Bearer whatever")), Ok(()));
    }

    #[test]
    fn right_token_passes_and_others_are_unauthenticated() {
        let mut auth = BearerAuth::new(Some("s3cret")).expect("valid token");
        assert_eq!(call(&mut auth, Some("Bearer s3cret")), Ok(()));
        assert_eq!(call(&mut auth, None), Err(Code::Unauthenticated));
        assert_eq!(call(&mut auth, Some("Bearer s3cre")), Err(Code::Unauthenticated));
        assert_eq!(call(&mut auth, Some("Bearer s3cret2")), Err(Code::Unauthenticated));
        assert_eq!(call(&mut auth, Some("Basic s3cret")), Err(Code::Unauthenticated));
        assert_eq!(call(&mut auth, Some("s3cret")), Err(Code::Unauthenticated));
    }

    #[test]
    fn unusable_tokens_are_rejected() {
        assert_eq!(BearerAuth::new(Some("")).map(|_| ()), Err(TokenError::Empty));
        assert_eq!(BearerAuth::new(Some("ab c")).map(|_| ()), Err(TokenError::BadCharacter { index: 2 }));
    }

    #[test]
    fn debug_hides_the_token() {
        let auth = BearerAuth::new(Some("s3cret")).expect("valid token");
        assert!(!format!("{auth:?}").contains("s3cret"));
    }

    #[test]
    fn a_token_that_differs_anywhere_or_in_length_is_refused() {
        let mut auth = BearerAuth::new(Some("abc")).expect("valid token");
        assert_eq!(call(&mut auth, Some("Bearer abc")), Ok(()));
        for wrong in ["Bearer abd", "Bearer xbc", "Bearer ab", "Bearer abcd", "Bearer "] {
            assert_eq!(call(&mut auth, Some(wrong)), Err(Code::Unauthenticated), "{wrong}");
        }
    }
}
