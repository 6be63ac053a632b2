//! A radix heap: a monotone priority queue for Dijkstra, whose popped keys never decrease.
//! Keys are non-negative f64 costs as their bit patterns (which order as the values do).
//! Each item lives in the bucket of the highest bit in which its key differs from the last
//! key popped; popping from bucket 0 is free, and refilling it redistributes one bucket, so
//! each item moves at most 64 times and in practice once or twice.

/// A min-queue of `(key, value)` with monotone pops.
#[derive(Debug)]
pub(crate) struct RadixHeap {
    buckets: Vec<Vec<(u64, u32)>>,
    last: u64,
    len: usize,
}

impl RadixHeap {
    pub(crate) fn new() -> Self {
        RadixHeap {
            buckets: (0..65).map(|_| Vec::new()).collect(),
            last: 0,
            len: 0,
        }
    }

    #[inline]
    fn bucket(&self, key: u64) -> usize {
        (64 - (key ^ self.last).leading_zeros()) as usize
    }

    /// Adds an item; `key` must not be below the last key popped.
    #[inline]
    pub(crate) fn push(&mut self, key: u64, value: u32) {
        debug_assert!(key >= self.last, "radix heap keys must not decrease");
        let b = self.bucket(key);
        self.buckets[b].push((key, value));
        self.len += 1;
    }

    /// Adds an item, raising a key below the last one popped to it (for keys that are
    /// monotone up to rounding, as A*'s f = g + h with a consistent heuristic).
    #[inline]
    pub(crate) fn push_clamped(&mut self, key: u64, value: u32) {
        self.push(key.max(self.last), value);
    }

    /// Every item's value, in no order (what is left in a queue whose order no longer
    /// matters: no bucket is redistributed).
    pub(crate) fn into_values(self) -> impl Iterator<Item = u32> {
        self.buckets.into_iter().flatten().map(|(_, v)| v)
    }

    /// Removes an item with the least key.
    #[inline]
    pub(crate) fn pop(&mut self) -> Option<(u64, u32)> {
        if self.len == 0 {
            return None;
        }
        if self.buckets[0].is_empty() {
            let b = (1..65).find(|b| !self.buckets[*b].is_empty())?;
            let items = std::mem::take(&mut self.buckets[b]);
            self.last = items.iter().map(|(k, _)| *k).min()?;
            for (k, v) in &items {
                let nb = self.bucket(*k);
                self.buckets[nb].push((*k, *v));
            }
            // Keep the emptied bucket's allocation for later.
            let mut items = items;
            items.clear();
            if self.buckets[b].is_empty() {
                self.buckets[b] = items;
            }
        }
        self.len -= 1;
        self.buckets[0].pop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pops_in_order_under_monotone_pushes() {
        let mut h = RadixHeap::new();
        let mut s: u64 = 7;
        let mut popped = Vec::new();
        h.push(0f64.to_bits(), 0);
        let mut last = 0.0f64;
        let mut n = 1;
        while let Some((k, _)) = h.pop() {
            let v = f64::from_bits(k);
            assert!(v >= last, "{v} after {last}");
            last = v;
            popped.push(v);
            for _ in 0..2 {
                if n < 5000 {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    h.push((v + (s % 1000) as f64 * 0.37).to_bits(), n);
                    n += 1;
                }
            }
        }
        assert_eq!(popped.len(), 5000);
    }

    #[test]
    fn into_values_gives_every_item_left() {
        let mut h = RadixHeap::new();
        for (i, k) in [5.0f64, 1.5, 9.25, 3.0, 1.5, 7.0, 2.0].iter().enumerate() {
            h.push(k.to_bits(), i as u32);
        }
        // The two least (1.5, twice) go; what is left moved between buckets on the way.
        assert_eq!(h.pop().map(|p| f64::from_bits(p.0)), Some(1.5));
        assert_eq!(h.pop().map(|p| f64::from_bits(p.0)), Some(1.5));
        h.push(4.0f64.to_bits(), 7);
        let mut left: Vec<u32> = h.into_values().collect();
        left.sort_unstable();
        assert_eq!(left, vec![0, 2, 3, 5, 6, 7]);
    }
}
