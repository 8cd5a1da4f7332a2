//! Configuration: the run's [`RuntimeConfig`], each stage's [`StageSpec`], the sink's
//! [`SinkSpec`], and how a thread budget (`jobs`) reduces worker counts.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// Input-channel capacity of a stage or sink when none is given: small, so that few items
/// (meshes can be large) wait between stages.
pub const DEFAULT_CAPACITY: usize = 2;

/// Settings of one run.
#[derive(Debug, Clone, Default)]
pub struct RuntimeConfig {
    /// Graceful stop: once set, the source pulls no further items and everything already
    /// emitted drains through the stages to the sink as usual.
    pub cancel: Option<Arc<AtomicBool>>,
    /// Most stage worker threads in total (the source thread and the calling thread, which
    /// runs the sink, are not counted). When the stages ask for more, workers are taken away
    /// one at a time as [`plan_workers`] describes; every stage keeps at least one.
    pub jobs: Option<usize>,
    /// How many items the source will emit, for progress bars; when `None`, the source
    /// iterator's `size_hint` is used if it is exact.
    pub expected_items: Option<u64>,
}

/// Name, worker count and input-channel capacity of one stage.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageSpec {
    /// Shown in metrics, spans (`stage` field) and failures; should be unique in a pipeline.
    pub name: String,
    /// Worker threads sharing the stage's input channel (at least 1).
    pub workers: usize,
    /// Items that may wait in the stage's input channel (0: a rendezvous hand-off).
    pub capacity: usize,
}

impl StageSpec {
    /// A stage with one worker and the [`DEFAULT_CAPACITY`].
    pub fn new(name: impl Into<String>) -> Self {
        StageSpec {
            name: name.into(),
            workers: 1,
            capacity: DEFAULT_CAPACITY,
        }
    }

    /// Sets the number of worker threads; 0 is raised to 1 (a stage needs a worker).
    #[must_use]
    pub fn workers(mut self, workers: usize) -> Self {
        self.workers = workers.max(1);
        self
    }

    /// Sets the input-channel capacity.
    #[must_use]
    pub fn capacity(mut self, capacity: usize) -> Self {
        self.capacity = capacity;
        self
    }
}

impl From<&str> for StageSpec {
    fn from(name: &str) -> Self {
        StageSpec::new(name)
    }
}

impl From<String> for StageSpec {
    fn from(name: String) -> Self {
        StageSpec::new(name)
    }
}

/// Name and input-channel capacity of the sink, which always runs on one thread: the one
/// that calls [`Run::wait`](super::Run::wait).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SinkSpec {
    /// Shown in metrics and spans, like a stage's name (e.g. `"reporter"`).
    pub name: String,
    /// Items that may wait in the sink's input channel.
    pub capacity: usize,
}

impl SinkSpec {
    /// A sink with the [`DEFAULT_CAPACITY`].
    pub fn new(name: impl Into<String>) -> Self {
        SinkSpec {
            name: name.into(),
            capacity: DEFAULT_CAPACITY,
        }
    }

    /// Sets the input-channel capacity.
    #[must_use]
    pub fn capacity(mut self, capacity: usize) -> Self {
        self.capacity = capacity;
        self
    }
}

impl From<&str> for SinkSpec {
    fn from(name: &str) -> Self {
        SinkSpec::new(name)
    }
}

impl From<String> for SinkSpec {
    fn from(name: String) -> Self {
        SinkSpec::new(name)
    }
}

/// Fits requested worker counts into a budget of `jobs` threads.
///
/// While the total exceeds `jobs`, one worker is taken from the stage that has kept the
/// largest fraction of its request (ties: the stage with more workers, then the earlier
/// stage), never going below 1. This shrinks stages roughly in proportion: `[1, 4, 2]` with
/// `jobs = 4` becomes `[1, 2, 1]`. A budget smaller than the number of stages still leaves one
/// worker per stage (a stage without workers would stall the run).
pub fn plan_workers(requested: &[usize], jobs: Option<usize>) -> Vec<usize> {
    let mut plan: Vec<usize> = requested.iter().map(|&w| w.max(1)).collect();
    let Some(jobs) = jobs else {
        return plan;
    };
    while plan.iter().sum::<usize>() > jobs {
        let mut best: Option<usize> = None;
        for i in 0..plan.len() {
            if plan[i] <= 1 {
                continue;
            }
            let better = match best {
                None => true,
                Some(b) => {
                    // plan[i] / req[i] > plan[b] / req[b], compared without division.
                    let lhs = plan[i] * requested[b].max(1);
                    let rhs = plan[b] * requested[i].max(1);
                    lhs > rhs || (lhs == rhs && plan[i] > plan[b])
                }
            };
            if better {
                best = Some(i);
            }
        }
        match best {
            Some(i) => plan[i] -= 1,
            None => break,
        }
    }
    plan
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_without_budget_keeps_requests() {
        assert_eq!(plan_workers(&[1, 4, 2], None), vec![1, 4, 2]);
        assert_eq!(plan_workers(&[0, 3], None), vec![1, 3]);
        assert_eq!(plan_workers(&[1, 4, 2], Some(16)), vec![1, 4, 2]);
    }

    #[test]
    fn plan_shrinks_in_proportion() {
        assert_eq!(plan_workers(&[1, 4, 2], Some(4)), vec![1, 2, 1]);
        assert_eq!(plan_workers(&[8, 8], Some(6)), vec![3, 3]);
        assert_eq!(plan_workers(&[2, 6], Some(4)), vec![1, 3]);
    }

    #[test]
    fn plan_never_below_one() {
        assert_eq!(plan_workers(&[3, 3, 3], Some(1)), vec![1, 1, 1]);
        assert_eq!(plan_workers(&[], Some(1)), Vec::<usize>::new());
    }

    #[test]
    fn specs_clamp_workers() {
        let s = StageSpec::new("x").workers(0).capacity(0);
        assert_eq!((s.workers, s.capacity), (1, 0));
        assert_eq!(SinkSpec::from("r").capacity, DEFAULT_CAPACITY);
    }
}
