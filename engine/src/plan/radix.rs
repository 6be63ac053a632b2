//! A radix heap: a monotone priority queue for Dijkstra, whose popped keys never decrease.
//! Keys are non-negative integers: route costs in units (see `super::StepUnits`).
//!
//! Keys are read in hexadecimal digits (4 bits, sixteen levels of sixteen buckets): an item
//! lives at the level of the highest digit in which its key differs from the last key
//! popped, in the bucket of its own digit there (level 0: keys equal to the last but for
//! the lowest digit, each bucket one key). Popping takes the lowest non-empty bucket
//! (a 16-bit mask a level finds it); where that is above level 0, its least key becomes the
//! last popped and its items move to lower levels. An item moves at most 15 times, and in
//! practice two or three: a binary radix heap (one bucket a bit) moved each of a search's
//! items about once for every bit its key spans (10–20 for costs that differ by rounding).

const LEVELS: usize = 16;
const DIGITS: usize = 16;

/// A min-queue of `(key, value)` with monotone pops.
#[derive(Debug)]
pub(crate) struct RadixHeap {
    /// `LEVELS × DIGITS` buckets, level-major.
    buckets: Vec<Vec<(u64, u32)>>,
    /// Per level, which digits' buckets are not empty.
    full: [u16; LEVELS],
    last: u64,
    len: usize,
}

impl RadixHeap {
    pub(crate) fn new() -> Self {
        RadixHeap {
            buckets: (0..LEVELS * DIGITS).map(|_| Vec::new()).collect(),
            full: [0; LEVELS],
            last: 0,
            len: 0,
        }
    }

    /// The bucket of `key` (not below the last key popped): level, digit.
    #[inline]
    fn slot(&self, key: u64) -> (usize, usize) {
        let x = key ^ self.last;
        let level = if x == 0 {
            0
        } else {
            (63 - x.leading_zeros() as usize) / 4
        };
        (level, ((key >> (4 * level)) & 15) as usize)
    }

    #[inline]
    fn put(&mut self, key: u64, value: u32) {
        let (level, digit) = self.slot(key);
        self.buckets[level * DIGITS + digit].push((key, value));
        self.full[level] |= 1 << digit;
    }

    /// Adds an item; `key` must not be below the last key popped.
    #[inline]
    pub(crate) fn push(&mut self, key: u64, value: u32) {
        debug_assert!(key >= self.last, "radix heap keys must not decrease");
        self.put(key, value);
        self.len += 1;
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
        // Level 0's bucket of the last key's own digit holds keys equal to it.
        let here = (self.last & 15) as usize;
        if self.full[0] & (1 << here) == 0 {
            // The lowest non-empty bucket: at each level, digits above the last key's
            // there (those below or equal hold nothing at that level but level 0's own).
            let (level, digit) = (0..LEVELS).find_map(|l| {
                let own = ((self.last >> (4 * l)) & 15) as u32;
                let above = u32::from(self.full[l]) & !((2u32 << own) - 1);
                (above != 0).then(|| (l, above.trailing_zeros() as usize))
            })?;
            let b = level * DIGITS + digit;
            let items = std::mem::take(&mut self.buckets[b]);
            self.full[level] &= !(1 << digit);
            self.last = items.iter().map(|(k, _)| *k).min()?;
            for &(k, v) in &items {
                self.put(k, v);
            }
            // Keep the emptied bucket's allocation for later.
            let mut items = items;
            items.clear();
            if self.buckets[b].is_empty() {
                self.buckets[b] = items;
            }
        }
        let here = (self.last & 15) as usize;
        let bucket = &mut self.buckets[here];
        let item = bucket.pop();
        if bucket.is_empty() {
            self.full[0] &= !(1 << here);
        }
        self.len -= 1;
        item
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

    /// Keys as a search makes them (costs near each other, many equal, differing in the
    /// low bits of the mantissa), pushed between pops: every pop's key equals a sorted
    /// reference's, and every item comes out once.
    #[test]
    fn pops_dense_keys_as_a_sorted_reference_does() {
        let mut h = RadixHeap::new();
        let mut reference = std::collections::BinaryHeap::new();
        let mut s: u64 = 0x9e37_79b9;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let base = 19_250.0f64;
        for i in 0..200u32 {
            let k = (base + (next() % 50) as f64 * 0.1).to_bits();
            h.push(k, i);
            reference.push(std::cmp::Reverse((k, i)));
        }
        let mut n = 200u32;
        let mut seen = vec![false; 20_000];
        while let Some((k, v)) = h.pop() {
            let std::cmp::Reverse((want, _)) = reference.pop().expect("as many items");
            assert_eq!(k, want, "pop {v}");
            assert!(!seen[v as usize], "item {v} twice");
            seen[v as usize] = true;
            let x = f64::from_bits(k);
            for _ in 0..(next() % 3) {
                if n < 20_000 {
                    // Equal keys, keys an ulp or a step above.
                    let d = match next() % 4 {
                        0 => 0.0,
                        1 => x * f64::EPSILON,
                        2 => 0.1,
                        _ => (next() % 1000) as f64 * 0.013,
                    };
                    let k2 = (x + d).to_bits();
                    h.push(k2, n);
                    reference.push(std::cmp::Reverse((k2, n)));
                    n += 1;
                }
            }
        }
        assert!(reference.is_empty());
        assert!(seen[..n as usize].iter().all(|&b| b), "{n} items");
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
