//! When a file is complete enough to read: its size and mtime unchanged for a settle window.
//!
//! Writers that take longer than the window between two writes should write under another
//! name (one without a mesh extension, e.g. `scan.off.part`, or a dot-file) and rename it
//! into place: a rename is atomic, so the daemon sees the whole file at once.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::journal::Signature;

/// A file seen but not yet stable.
#[derive(Debug, Clone, Copy)]
struct Observation {
    signature: Option<Signature>,
    since: Instant,
}

/// Files waiting to become stable.
#[derive(Debug)]
pub struct Settle {
    window: Duration,
    waiting: HashMap<PathBuf, Observation>,
}

impl Settle {
    /// Files count as stable after `window` without a change of size or mtime.
    pub fn new(window: Duration) -> Self {
        Settle {
            window,
            waiting: HashMap::new(),
        }
    }

    /// Starts (or keeps) watching `path`; an event on a waiting file restarts its window.
    pub fn observe(&mut self, path: PathBuf, now: Instant) {
        self.waiting.insert(
            path,
            Observation {
                signature: None,
                since: now,
            },
        );
    }

    /// True when `path` is waiting.
    pub fn contains(&self, path: &std::path::Path) -> bool {
        self.waiting.contains_key(path)
    }

    /// Files waiting.
    pub fn len(&self) -> usize {
        self.waiting.len()
    }

    /// True when nothing waits.
    pub fn is_empty(&self) -> bool {
        self.waiting.is_empty()
    }

    /// Looks at every waiting file with `stat` (None: gone, dropped) and returns those whose
    /// signature has not changed for the window, removing them.
    pub fn poll(
        &mut self,
        now: Instant,
        mut stat: impl FnMut(&std::path::Path) -> Option<Signature>,
    ) -> Vec<(PathBuf, Signature)> {
        let mut stable = Vec::new();
        self.waiting.retain(|path, observation| {
            let Some(current) = stat(path) else {
                return false;
            };
            if observation.signature != Some(current) {
                *observation = Observation {
                    signature: Some(current),
                    since: now,
                };
                return true;
            }
            if now.duration_since(observation.since) >= self.window {
                stable.push((path.clone(), current));
                return false;
            }
            true
        });
        stable
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_stable_only_after_a_window_without_change() {
        let window = Duration::from_millis(500);
        let mut settle = Settle::new(window);
        let t0 = Instant::now();
        let mut size = 10;
        settle.observe("a.off".into(), t0);
        let sig = |size| {
            Some(Signature {
                size,
                mtime_ns: size,
            })
        };
        assert!(settle.poll(t0, |_| sig(size)).is_empty());
        size = 20; // still growing
        assert!(settle.poll(t0 + window, |_| sig(size)).is_empty());
        assert!(
            settle
                .poll(t0 + window + window / 2, |_| sig(size))
                .is_empty()
        );
        let stable = settle.poll(t0 + 2 * window, |_| sig(size));
        assert_eq!(stable, [("a.off".into(), sig(20).unwrap())]);
        assert!(settle.is_empty());
        settle.observe("gone.off".into(), t0);
        assert!(settle.poll(t0 + 3 * window, |_| None).is_empty());
        assert!(settle.is_empty());
    }
}
