//! The generic stage-worker runtime (being written): stages on bounded channels.
