//! Fixed-capacity FIFO storage of flat `f32` rows.
//!
//! One `Vec<f32>` of `capacity × row_len` values is allocated up front and never grows: a row
//! is a plain slice of it, so inserting costs one `memcpy` and no allocation, sampling reads
//! rows in place, and the memory per stored row is exactly the row's bytes
//! (`row_len × 4`; the default 284-value row is 1136 B) with no per-row header or pointer.
//! The allocation is zero-filled (`calloc`), so the OS commits pages only as rows arrive.

/// See the module docs. Slots are filled `0, 1, …, capacity − 1` and then overwritten in the
/// same order, oldest first.
#[derive(Debug, Clone)]
pub struct Ring {
    data: Vec<f32>,
    row_len: usize,
    capacity: usize,
    len: usize,
    /// Slot the next row goes to.
    next: usize,
}

impl Ring {
    /// # Panics
    /// If `capacity` or `row_len` is 0 (nothing could ever be stored), or if
    /// `capacity × row_len` overflows `usize`.
    pub fn new(capacity: usize, row_len: usize) -> Ring {
        assert!(capacity > 0, "Ring capacity must be at least 1");
        assert!(row_len > 0, "Ring row_len must be at least 1");
        let n = capacity
            .checked_mul(row_len)
            .expect("Ring capacity × row_len overflows usize");
        Ring {
            data: vec![0.0; n],
            row_len,
            capacity,
            len: 0,
            next: 0,
        }
    }

    /// Copies `row` into the oldest slot (or the next empty one) and returns that slot.
    ///
    /// # Panics
    /// If `row.len() != row_len`; `Replay::insert` checks this and reports an error instead.
    pub fn push(&mut self, row: &[f32]) -> usize {
        assert_eq!(row.len(), self.row_len, "row length");
        let slot = self.next;
        let at = slot * self.row_len;
        self.data[at..at + self.row_len].copy_from_slice(row);
        self.next = if slot + 1 == self.capacity {
            0
        } else {
            slot + 1
        };
        self.len = (self.len + 1).min(self.capacity);
        slot
    }

    /// # Panics
    /// If `slot >= len()`: an empty slot holds no row.
    pub fn row(&self, slot: usize) -> &[f32] {
        assert!(slot < self.len, "slot {slot} is empty (len {})", self.len);
        let at = slot * self.row_len;
        &self.data[at..at + self.row_len]
    }

    /// The slot that the next `push` overwrites (the oldest row once full).
    pub fn next_slot(&self) -> usize {
        self.next
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn is_full(&self) -> bool {
        self.len == self.capacity
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn row_len(&self) -> usize {
        self.row_len
    }

    /// Bytes of row storage: `capacity × row_len × 4`, whether or not the slots are filled yet.
    pub fn memory_bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overwrites_oldest_first() {
        let mut r = Ring::new(3, 2);
        assert!(r.is_empty());
        let slots: Vec<usize> = (0..7).map(|k| r.push(&[k as f32, -(k as f32)])).collect();
        assert_eq!(slots, [0, 1, 2, 0, 1, 2, 0]);
        assert!(r.is_full());
        assert_eq!(r.len(), 3);
        // Rows 4, 5, 6 survive; 6 went to slot 0, so slot 1 (row 4) is the oldest.
        assert_eq!(r.row(0), &[6.0, -6.0]);
        assert_eq!(r.row(1), &[4.0, -4.0]);
        assert_eq!(r.row(2), &[5.0, -5.0]);
        assert_eq!(r.next_slot(), 1);
    }

    #[test]
    fn memory_is_the_rows_bytes() {
        let r = Ring::new(65536, 283);
        assert_eq!(r.memory_bytes(), 65536 * 283 * 4);
        assert_eq!(r.memory_bytes(), 74_186_752);
    }

    #[test]
    #[should_panic(expected = "empty")]
    fn reading_an_empty_slot_panics() {
        let r = Ring::new(4, 1);
        let _ = r.row(0);
    }
}
