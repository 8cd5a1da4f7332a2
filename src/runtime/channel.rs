//! The two ends of a bounded edge, wrapped so that every wait is measured where it happens:
//! [`Inbox::recv`] records starvation and queue depth, [`Outbox::send`] records blocking.

use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};

use super::envelope::Envelope;
use super::metrics::StageMetrics;

/// A worker's end of its stage's input channel.
pub(crate) struct Inbox<'m, T> {
    rx: Receiver<Envelope<T>>,
    stage: &'m StageMetrics,
}

impl<'m, T> Inbox<'m, T> {
    pub(crate) fn new(rx: Receiver<Envelope<T>>, stage: &'m StageMetrics) -> Self {
        Inbox { rx, stage }
    }

    /// The next item, or `None` once every upstream sender is gone and the channel is empty.
    ///
    /// Samples the queue depth (items waiting when the worker asks) and adds the time spent
    /// waiting to the stage's starved time.
    pub(crate) fn recv(&self) -> Option<Envelope<T>> {
        let depth = self.rx.len();
        let t0 = Instant::now();
        let item = self.rx.recv().ok();
        self.stage.record_starved(t0.elapsed());
        if item.is_some() {
            self.stage.record_depth(depth);
            self.stage.queue_pop();
            self.stage.add_in();
        }
        item
    }
}

/// The receiving row has no thread left; the item could not be delivered.
#[derive(Debug)]
pub(crate) struct Gone;

/// A worker's end of the next row's input channel.
pub(crate) struct Outbox<'m, T> {
    tx: Sender<Envelope<T>>,
    from: &'m StageMetrics,
    to: &'m StageMetrics,
}

impl<'m, T> Outbox<'m, T> {
    pub(crate) fn new(
        tx: Sender<Envelope<T>>,
        from: &'m StageMetrics,
        to: &'m StageMetrics,
    ) -> Self {
        Outbox { tx, from, to }
    }

    /// Hands `item` on, waiting while the channel is full (that wait is the sending row's
    /// blocked time). Fails, dropping the item, only if the receiving row is gone.
    pub(crate) fn send(&self, item: Envelope<T>) -> Result<(), Gone> {
        let t0 = Instant::now();
        let sent = self.tx.send(item);
        self.from.record_blocked(t0.elapsed());
        match sent {
            Ok(()) => {
                self.to.queue_push();
                Ok(())
            }
            Err(_) => Err(Gone),
        }
    }
}
