//! What travels between stages: the [`Envelope`] around one item, the [`Failure`] that ends an
//! item, and the [`StageError`] a stage function returns.

use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// One item on its way through the pipeline: identity, provenance, timings and the payload.
///
/// The runtime reads only `id`, `name` and `payload`; `path` and `params` are carried for the
/// stages and the sink, uninterpreted.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope<T> {
    /// Sequence number, assigned by the runtime when the source emits the item (0, 1, 2, …
    /// in emission order); whatever the source put here is overwritten.
    pub id: u64,
    /// The item's key (for example a file-name-safe mesh id); shown in spans and failures.
    pub name: String,
    /// Where the item came from.
    pub path: PathBuf,
    /// The run's parameters for this item; the runtime never looks inside.
    pub params: serde_json::Value,
    /// `(stage name, seconds inside the stage function)` for every stage that ran on the
    /// item, in pipeline order (a stage that failed records its time too).
    pub timings: Vec<(String, f64)>,
    /// The last stage's output, or the failure that ended the item.
    pub payload: Result<T, Failure>,
}

impl<T> Envelope<T> {
    /// A fresh envelope for a source: `params` is `null`, no timings, id 0 (set on emission).
    pub fn new(name: impl Into<String>, path: impl Into<PathBuf>, value: T) -> Self {
        Envelope {
            id: 0,
            name: name.into(),
            path: path.into(),
            params: serde_json::Value::Null,
            timings: Vec::new(),
            payload: Ok(value),
        }
    }

    /// The same envelope with `params` set (builder style, for sources).
    #[must_use]
    pub fn with_params(mut self, params: serde_json::Value) -> Self {
        self.params = params;
        self
    }

    /// Whether the item is still healthy (no stage has failed on it).
    pub fn is_ok(&self) -> bool {
        self.payload.is_ok()
    }

    /// Seconds the item spent in the stage called `stage`, if that stage ran on it.
    pub fn timing(&self, stage: &str) -> Option<f64> {
        self.timings
            .iter()
            .find(|(name, _)| name == stage)
            .map(|&(_, s)| s)
    }

    /// Replaces the payload, keeping identity and timings; how a stage's output (or failure)
    /// moves into the envelope that goes downstream.
    pub fn with_payload<U>(self, payload: Result<U, Failure>) -> Envelope<U> {
        Envelope {
            id: self.id,
            name: self.name,
            path: self.path,
            params: self.params,
            timings: self.timings,
            payload,
        }
    }
}

/// Why an item stopped: the stage that failed and its message (an error or a panic).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Failure {
    /// Name of the stage (or sink) whose function failed.
    pub stage: String,
    /// The error's message with its chain of causes, or `panic: <payload>` for a panic.
    pub message: String,
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.stage, self.message)
    }
}

impl std::error::Error for Failure {}

/// The error a stage function returns: a message. Any `std::error::Error` converts into it
/// with `?` (its chain of sources is kept in the message, `outer: inner: …`).
///
/// Deliberately not an `Error` itself (like `anyhow::Error`), which is what allows the
/// blanket conversion.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageError {
    message: String,
}

impl StageError {
    /// An error with this message (for failures that are not a `std::error::Error`).
    pub fn msg(message: impl fmt::Display) -> Self {
        StageError {
            message: message.to_string(),
        }
    }

    /// The message, as it will appear in [`Failure::message`].
    pub fn message(&self) -> &str {
        &self.message
    }
}

impl fmt::Display for StageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl<E: std::error::Error> From<E> for StageError {
    fn from(error: E) -> Self {
        let mut message = error.to_string();
        let mut source = error.source();
        while let Some(cause) = source {
            message.push_str(": ");
            message.push_str(&cause.to_string());
            source = cause.source();
        }
        StageError { message }
    }
}

/// The text of a panic payload: the `&str` or `String` given to `panic!`, else a placeholder.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(non-string panic payload)".to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Outer(std::io::Error);
    impl fmt::Display for Outer {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("reading mesh")
        }
    }
    impl std::error::Error for Outer {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn stage_error_keeps_the_cause_chain() {
        let inner = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e: StageError = Outer(inner).into();
        assert_eq!(e.message(), "reading mesh: no such file");
        assert_eq!(StageError::msg(42).to_string(), "42");
    }

    #[test]
    fn panic_message_from_str_string_and_other() {
        let p = std::panic::catch_unwind(|| panic!("static text")).unwrap_err();
        assert_eq!(panic_message(p.as_ref()), "static text");
        let n = 7;
        let p = std::panic::catch_unwind(|| panic!("formatted {n}")).unwrap_err();
        assert_eq!(panic_message(p.as_ref()), "formatted 7");
        let p = std::panic::catch_unwind(|| std::panic::panic_any(13_u32)).unwrap_err();
        assert_eq!(panic_message(p.as_ref()), "(non-string panic payload)");
    }

    #[test]
    fn with_payload_keeps_identity_and_timings() {
        let mut e = Envelope::new("bunny", "/data/bunny.ply", 3_u32)
            .with_params(serde_json::json!({"k": 10}));
        e.id = 5;
        e.timings.push(("load".into(), 0.25));
        let f = e.with_payload::<String>(Err(Failure {
            stage: "eigen".into(),
            message: "no convergence".into(),
        }));
        assert_eq!(f.id, 5);
        assert_eq!(f.name, "bunny");
        assert_eq!(f.params["k"], 10);
        assert_eq!(f.timing("load"), Some(0.25));
        assert_eq!(f.timing("eigen"), None);
        assert!(!f.is_ok());
    }
}
