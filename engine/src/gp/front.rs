//! A vector whose oldest elements are retired in amortised O(1): what a model keeps per
//! answer (points, targets, weights, times, lines, weights in α, the residual, the time
//! weights) loses its first element each time the oldest answer leaves the window, and a
//! `Vec::remove(0)` would move every answer held each time.

/// A vector read as the slice of its live elements, `[head..]` of its storage; the first
/// one is retired by moving `head`, and the storage is compacted (the live elements moved
/// down once) when the dead prefix reaches the live part's length, so each retirement
/// costs O(1) amortised and the storage holds at most twice the live elements (plus
/// [`COMPACT_AT`]).
#[derive(Debug, Clone, Default)]
pub(crate) struct FrontVec<T> {
    items: Vec<T>,
    head: usize,
}

/// The dead prefix below which a vector is never compacted (moving a few elements down
/// more often than this costs more than the memory it frees).
const COMPACT_AT: usize = 64;

impl<T> FrontVec<T> {
    pub(crate) fn with_capacity(n: usize) -> Self {
        FrontVec {
            items: Vec::with_capacity(n),
            head: 0,
        }
    }

    pub(crate) fn push(&mut self, v: T) {
        self.items.push(v);
    }

    /// Retires the first live element (none where empty).
    pub(crate) fn remove_first(&mut self) {
        if self.head == self.items.len() {
            return;
        }
        self.head += 1;
        if self.head >= COMPACT_AT && 2 * self.head >= self.items.len() {
            self.items.drain(..self.head);
            self.head = 0;
        }
    }
}

impl<T> From<Vec<T>> for FrontVec<T> {
    fn from(items: Vec<T>) -> Self {
        FrontVec { items, head: 0 }
    }
}

impl<T> FromIterator<T> for FrontVec<T> {
    fn from_iter<I: IntoIterator<Item = T>>(iter: I) -> Self {
        Vec::from_iter(iter).into()
    }
}

impl<T> std::ops::Deref for FrontVec<T> {
    type Target = [T];

    fn deref(&self) -> &[T] {
        &self.items[self.head..]
    }
}

impl<T> std::ops::DerefMut for FrontVec<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.items[self.head..]
    }
}

impl<'a, T> IntoIterator for &'a FrontVec<T> {
    type Item = &'a T;
    type IntoIter = std::slice::Iter<'a, T>;

    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

/// Equal where the live elements are (what was retired is gone).
impl<T: PartialEq> PartialEq for FrontVec<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retiring_keeps_the_live_elements_in_order_and_the_storage_bounded() {
        let mut v: FrontVec<u32> = (0..10).collect();
        let mut reference: std::collections::VecDeque<u32> = (0..10).collect();
        let mut next = 10;
        for round in 0..5_000u32 {
            // Two in, one out (then as many out as in, for a while): the live slice always
            // equals the reference deque's.
            let pushes = if round < 3_000 { 2 } else { 1 };
            for _ in 0..pushes {
                v.push(next);
                reference.push_back(next);
                next += 1;
            }
            v.remove_first();
            reference.pop_front();
            if round % 97 == 0 {
                assert_eq!(
                    &*v,
                    reference.iter().copied().collect::<Vec<_>>().as_slice()
                );
            }
            assert!(v.items.len() <= 2 * v.len() + COMPACT_AT, "round {round}");
        }
        assert_eq!(v.len(), reference.len());
        assert_eq!(v.first(), reference.front());
        v[0] = 7;
        assert_eq!(v[0], 7);
        // Equality reads the live elements alone.
        let same: FrontVec<u32> = v.to_vec().into();
        assert_eq!(v, same);
        // Retiring from an empty vector does nothing.
        let mut e: FrontVec<u32> = FrontVec::with_capacity(4);
        e.remove_first();
        assert!(e.is_empty());
    }
}
