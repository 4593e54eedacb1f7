//! A bounded priority queue for A*: a binary min-heap in fixed storage that, when full, drops
//! its worst entry (or the new one, if that is worse) instead of failing, and remembers the best
//! key it ever dropped — so the planner can still say whether its answer is provably optimal.

use heapless::Vec;

/// What [`OpenList::push`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pushed<T> {
    /// Stored; nothing was dropped.
    Stored,
    /// Stored, and the worst entry (key, item) was dropped to make room.
    Evicted(f32, T),
    /// The list was full and the new entry was the worst: it was dropped.
    Rejected,
}

/// A bounded min-heap of `(key, item)` with capacity `N`.
///
/// ```
/// use grab_core::plan::open_list::{OpenList, Pushed};
/// let mut open: OpenList<u32, 2> = OpenList::new();
/// assert_eq!(open.push(3.0, 30), Pushed::Stored);
/// assert_eq!(open.push(1.0, 10), Pushed::Stored);
/// assert_eq!(open.push(2.0, 20), Pushed::Evicted(3.0, 30)); // full: the worst goes
/// assert_eq!(open.push(9.0, 90), Pushed::Rejected);
/// assert_eq!(open.best_dropped(), Some(3.0)); // the best key ever dropped
/// assert_eq!(open.pop(), Some((1.0, 10)));
/// assert_eq!(open.pop(), Some((2.0, 20)));
/// assert_eq!(open.pop(), None);
/// ```
#[derive(Clone, Debug)]
pub struct OpenList<T: Copy, const N: usize> {
    heap: Vec<(f32, T), N>,
    best_dropped: Option<f32>,
    limit: usize,
}

impl<T: Copy, const N: usize> Default for OpenList<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Copy, const N: usize> OpenList<T, N> {
    /// An empty list.
    pub const fn new() -> Self {
        OpenList {
            heap: Vec::new(),
            best_dropped: None,
            limit: N,
        }
    }

    /// Hold at most `n` entries (clamped to `1..=N`); entries beyond a lowered limit stay until
    /// popped, but no push grows the list past it.
    pub fn set_limit(&mut self, n: usize) {
        self.limit = n.clamp(1, N.max(1));
    }

    /// The entry limit (`N` unless [`Self::set_limit`] lowered it).
    pub fn limit(&self) -> usize {
        self.limit
    }

    /// Remove everything and forget dropped keys.
    pub fn clear(&mut self) {
        self.heap.clear();
        self.best_dropped = None;
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.heap.len()
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.heap.is_empty()
    }

    /// The smallest key ever dropped because the list was full (`None` if nothing was dropped).
    pub fn best_dropped(&self) -> Option<f32> {
        self.best_dropped
    }

    /// The smallest key, without removing it.
    pub fn peek_key(&self) -> Option<f32> {
        self.heap.first().map(|e| e.0)
    }

    /// Insert. NaN keys are treated as +∞.
    pub fn push(&mut self, key: f32, item: T) -> Pushed<T> {
        let key = if key.is_nan() { f32::INFINITY } else { key };
        let pushed = if self.heap.len() < self.limit {
            self.heap.push((key, item))
        } else {
            Err((key, item))
        };
        match pushed {
            Ok(()) => {
                let last = self.heap.len() - 1;
                self.sift_up(last);
                Pushed::Stored
            }
            Err(entry) => {
                // Full: the worst entry is a leaf.
                let n = self.heap.len();
                let mut worst = n / 2;
                for i in n / 2..n {
                    if self.heap[i].0 > self.heap[worst].0 {
                        worst = i;
                    }
                }
                if n == 0 || entry.0 >= self.heap[worst].0 {
                    self.note_dropped(entry.0);
                    return Pushed::Rejected;
                }
                let old = self.heap[worst];
                self.note_dropped(old.0);
                self.heap[worst] = entry;
                self.sift_up(worst);
                Pushed::Evicted(old.0, old.1)
            }
        }
    }

    /// Remove and return the entry with the smallest key.
    pub fn pop(&mut self) -> Option<(f32, T)> {
        let last = self.heap.pop()?;
        let Some(first) = self.heap.first_mut() else {
            return Some(last);
        };
        let top = core::mem::replace(first, last);
        self.sift_down(0);
        Some(top)
    }

    fn note_dropped(&mut self, key: f32) {
        self.best_dropped = Some(match self.best_dropped {
            Some(k) => k.min(key),
            None => key,
        });
    }

    // Both sifts move a hole instead of swapping: one copy per level.
    fn sift_up(&mut self, mut i: usize) {
        let h = self.heap.as_mut_slice();
        let Some(&item) = h.get(i) else {
            return;
        };
        while i > 0 {
            let p = (i - 1) / 2;
            if item.0 < h[p].0 {
                h[i] = h[p];
                i = p;
            } else {
                break;
            }
        }
        h[i] = item;
    }

    // Bottom-up ("Wegener's"): the hole goes all the way down the path of smaller children (the
    // child choice without a branch: which child is smaller is a coin toss the predictor keeps
    // losing), then the item rises from there to its place. The keys along that path never fall,
    // so the item ends where the usual sift (stop at the first child not smaller than the item)
    // puts it: the same heap, entry for entry (`sift_down_reference` in the tests).
    fn sift_down(&mut self, start: usize) {
        let h = self.heap.as_mut_slice();
        let n = h.len();
        let Some(&item) = h.get(start) else {
            return;
        };
        let mut i = start;
        loop {
            let l = 2 * i + 1;
            if l + 1 < n {
                // Ties go to the left child, as in the usual sift.
                let c = l + (h[l + 1].0 < h[l].0) as usize;
                h[i] = h[c];
                i = c;
            } else {
                if l < n {
                    h[i] = h[l];
                    i = l;
                }
                break;
            }
        }
        // Rise past the path's keys not below the item's (the usual sift leaves those below it).
        while i > start {
            let p = (i - 1) / 2;
            if h[p].0 >= item.0 {
                h[i] = h[p];
                i = p;
            } else {
                break;
            }
        }
        h[i] = item;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Against a model: the list keeps exactly the N smallest keys seen and pops them in order.
        #[test]
        fn keeps_the_smallest(keys in proptest::collection::vec(0u16..1000, 0..200)) {
            let mut open: OpenList<usize, 16> = OpenList::new();
            for (i, k) in keys.iter().enumerate() {
                open.push(*k as f32, i);
            }
            let mut sorted: std::vec::Vec<u16> = keys.clone();
            sorted.sort();
            let kept: std::vec::Vec<f32> = sorted.iter().take(16).map(|k| *k as f32).collect();
            let mut popped = std::vec::Vec::new();
            while let Some((k, _)) = open.pop() {
                popped.push(k);
            }
            prop_assert_eq!(popped, kept);
            if keys.len() > 16 {
                prop_assert_eq!(open.best_dropped(), Some(sorted[16] as f32));
            } else {
                prop_assert_eq!(open.best_dropped(), None);
            }
        }
    }

    /// The textbook sift-down (stop at the first child not smaller than the item), which
    /// `sift_down` must match entry for entry.
    fn sift_down_reference(h: &mut [(f32, usize)], mut i: usize) {
        let n = h.len();
        let item = h[i];
        loop {
            let l = 2 * i + 1;
            if l >= n {
                break;
            }
            let r = l + 1;
            let c = if r < n && h[r].0 < h[l].0 { r } else { l };
            if h[c].0 < item.0 {
                h[i] = h[c];
                i = c;
            } else {
                break;
            }
        }
        h[i] = item;
    }

    proptest! {
        /// Pops leave exactly the heap the textbook sift-down leaves (so equal keys come out in
        /// the same order as before), with many equal keys and pushes between pops.
        #[test]
        fn pop_matches_the_textbook_sift(
            ops in proptest::collection::vec((0u8..6, proptest::bool::weighted(0.35)), 0..300)
        ) {
            let mut open: OpenList<usize, 64> = OpenList::new();
            let mut model: std::vec::Vec<(f32, usize)> = std::vec::Vec::new();
            for (i, (key, pop)) in ops.into_iter().enumerate() {
                if pop {
                    let got = open.pop();
                    let want = if model.is_empty() {
                        None
                    } else {
                        let last = model.pop().unwrap();
                        if model.is_empty() {
                            Some(last)
                        } else {
                            let top = core::mem::replace(&mut model[0], last);
                            sift_down_reference(&mut model, 0);
                            Some(top)
                        }
                    };
                    prop_assert_eq!(got, want);
                } else if open.len() < 64 {
                    open.push(key as f32, i);
                    model.push((key as f32, i));
                    // The model's sift-up: the same as the list's.
                    let mut j = model.len() - 1;
                    let item = model[j];
                    while j > 0 && item.0 < model[(j - 1) / 2].0 {
                        model[j] = model[(j - 1) / 2];
                        j = (j - 1) / 2;
                    }
                    model[j] = item;
                }
                prop_assert_eq!(open.heap.as_slice(), model.as_slice());
            }
        }
    }

    #[test]
    fn a_lowered_limit_bounds_the_list() {
        let mut open: OpenList<u8, 8> = OpenList::new();
        open.set_limit(2);
        assert_eq!(open.limit(), 2);
        assert_eq!(open.push(3.0, 3), Pushed::Stored);
        assert_eq!(open.push(1.0, 1), Pushed::Stored);
        assert_eq!(open.push(2.0, 2), Pushed::Evicted(3.0, 3));
        assert_eq!(open.len(), 2);
        open.set_limit(0);
        assert_eq!(open.limit(), 1);
        open.set_limit(100);
        assert_eq!(open.limit(), 8);
    }

    #[test]
    fn nan_is_last() {
        let mut open: OpenList<u8, 4> = OpenList::new();
        open.push(f32::NAN, 1);
        open.push(5.0, 2);
        assert_eq!(open.pop(), Some((5.0, 2)));
        assert_eq!(open.pop().map(|e| e.1), Some(1));
    }
}
