//! Ordering by header stamp through a bounded window. Messages arrive in
//! `log_time` order, but a stamp can lag its log time (a detector stamps the
//! image it started from). An item is released once the newest stamp seen
//! (on any topic) is at least its stamp plus the window, so stamps that lag
//! the others by less than the window come out in stamp order, and memory is
//! bounded by the window whatever clock the stamps use. An item whose stamp
//! is earlier than one already released is late: it is counted and dropped,
//! never released out of order.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Default window: 0.5 s.
pub const DEFAULT_WINDOW_NS: i64 = 500_000_000;

/// A reorder buffer over items of type `T` keyed by stamp (ns).
pub struct ReorderWindow<T> {
    window_ns: i64,
    heap: BinaryHeap<Reverse<(i64, u64, Slot<T>)>>,
    sequence: u64,
    newest_stamp: i64,
    released_up_to: Option<i64>,
    late: u64,
}

/// Heap payload that does not take part in the ordering.
struct Slot<T>(T);

impl<T> PartialEq for Slot<T> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}
impl<T> Eq for Slot<T> {}
impl<T> PartialOrd for Slot<T> {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl<T> Ord for Slot<T> {
    fn cmp(&self, _: &Self) -> std::cmp::Ordering {
        std::cmp::Ordering::Equal
    }
}

impl<T> ReorderWindow<T> {
    pub fn new(window_ns: i64) -> Self {
        Self {
            window_ns: window_ns.max(0),
            heap: BinaryHeap::new(),
            sequence: 0,
            newest_stamp: i64::MIN,
            released_up_to: None,
            late: 0,
        }
    }

    /// Items dropped because they came later than the window allows.
    pub fn late(&self) -> u64 {
        self.late
    }

    /// Adds an item with its stamp; returns the items that can now be
    /// released, in stamp order (ties in arrival order).
    pub fn push(&mut self, stamp_ns: i64, item: T) -> Vec<T> {
        if self.released_up_to.is_some_and(|r| stamp_ns < r) {
            self.late += 1;
        } else {
            self.sequence += 1;
            self.heap.push(Reverse((stamp_ns, self.sequence, Slot(item))));
        }
        self.newest_stamp = self.newest_stamp.max(stamp_ns);
        self.release_until(self.newest_stamp.saturating_sub(self.window_ns))
    }

    /// Everything still buffered, in stamp order.
    pub fn finish(&mut self) -> Vec<T> {
        self.release_until(i64::MAX)
    }

    fn release_until(&mut self, limit: i64) -> Vec<T> {
        let mut out = Vec::new();
        while self.heap.peek().is_some_and(|Reverse((s, _, _))| *s <= limit) {
            let Reverse((s, _, Slot(item))) = self.heap.pop().expect("peeked");
            self.released_up_to = Some(s);
            out.push(item);
        }
        out
    }
}

/// An iterator of `Result<T, E>` items put in stamp order through a
/// [`ReorderWindow`]: what a caller loops over. An error from the source is
/// passed on at once (and ends nothing: the caller decides); [`Self::late`]
/// counts the items dropped as late so far.
pub struct ByStamp<I, T, F> {
    source: I,
    stamp: F,
    window: ReorderWindow<T>,
    ready: std::collections::VecDeque<T>,
    finished: bool,
}

impl<I, T, E, F> ByStamp<I, T, F>
where
    I: Iterator<Item = Result<T, E>>,
    F: FnMut(&T) -> i64,
{
    /// `source` reordered by `stamp` through a window of `window_ns`.
    pub fn new(source: I, window_ns: i64, stamp: F) -> Self {
        Self { source, stamp, window: ReorderWindow::new(window_ns), ready: Default::default(), finished: false }
    }

    /// Items dropped because they came later than the window allows.
    pub fn late(&self) -> u64 {
        self.window.late()
    }
}

impl<I, T, E, F> Iterator for ByStamp<I, T, F>
where
    I: Iterator<Item = Result<T, E>>,
    F: FnMut(&T) -> i64,
{
    type Item = Result<T, E>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(item) = self.ready.pop_front() {
                return Some(Ok(item));
            }
            if self.finished {
                return None;
            }
            match self.source.next() {
                Some(Ok(item)) => {
                    let stamp = (self.stamp)(&item);
                    self.ready.extend(self.window.push(stamp, item));
                }
                Some(Err(e)) => return Some(Err(e)),
                None => {
                    self.finished = true;
                    self.ready.extend(self.window.finish());
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lagging_stamps_within_the_window_come_out_in_stamp_order() {
        let mut w = ReorderWindow::new(100);
        let mut out = Vec::new();
        // Arrival order; the detection's stamp lags the IMU's by 80.
        for (stamp, name) in [(10, "imu0"), (20, "imu1"), (85, "imu2"), (5, "det"), (90, "imu3"), (200, "imu4")] {
            out.extend(w.push(stamp, name));
        }
        out.extend(w.finish());
        assert_eq!(out, ["det", "imu0", "imu1", "imu2", "imu3", "imu4"]);
        assert_eq!(w.late(), 0);
    }

    #[test]
    fn later_than_the_window_is_counted_not_reordered_wrong() {
        let mut w = ReorderWindow::new(50);
        let mut out = Vec::new();
        out.extend(w.push(0, 0));
        out.extend(w.push(100, 1)); // releases 0
        out.extend(w.push(200, 2)); // releases 1
        out.extend(w.push(50, 3)); // stamp 50 < released 100: late
        out.extend(w.finish());
        assert_eq!(out, [0, 1, 2]);
        assert_eq!(w.late(), 1);
    }

    #[test]
    fn memory_is_bounded_by_the_window_even_when_stamps_lead_log_time() {
        let mut w = ReorderWindow::new(100);
        let mut released = 0;
        for k in 0..10_000i64 {
            released += w.push(1_000_000 + 10 * k, k).len();
            assert!(w.heap.len() <= 11, "{} buffered", w.heap.len());
        }
        assert_eq!(released + w.finish().len(), 10_000);
    }

    #[test]
    fn the_iterator_reorders_passes_errors_on_and_flushes_at_the_end() {
        let source = vec![
            Ok((10, "imu0")),
            Ok((5, "det")),
            Err("broken"),
            Ok((200, "imu1")),
            Ok((150, "lagging")),
            Ok((20, "late")),
        ];
        let mut it = ByStamp::new(source.into_iter(), 50, |&(stamp, _): &(i64, &str)| stamp);
        let out: Vec<Result<&str, &str>> = it.by_ref().map(|r| r.map(|(_, n)| n)).collect();
        // The error comes as it is read; stamp 200 releases "det" and "imu0"
        // (up to 150); "lagging" (150) is released by the same bound; "late"
        // (20, after 150 was released) is dropped and counted; "imu1" at the end.
        assert_eq!(out, [Err("broken"), Ok("det"), Ok("imu0"), Ok("lagging"), Ok("imu1")]);
        assert_eq!(it.late(), 1);
        assert!(it.next().is_none(), "finished stays finished");
    }
}
