//! Parallel work over the consecutive sub-slices of one buffer that a view's tile lists
//! define, without building a vector of slices per view.

use rayon::prelude::*;

/// A pointer the tasks below share; each task derives its own disjoint slice from it.
struct Base<T>(*mut T);
impl<T> Clone for Base<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Base<T> {}
impl<T> Base<T> {
    /// Through a method, so that closures capture the whole (Sync) wrapper, not its field.
    fn get(self) -> *mut T {
        self.0
    }
}
// Safety: only used by `par_ranges_mut`, whose tasks touch disjoint ranges.
unsafe impl<T: Send> Send for Base<T> {}
unsafe impl<T: Send> Sync for Base<T> {}

/// Calls `f(k, &mut data[a..b])` for each `ranges[k] = (a, b)`, in parallel. The ranges must
/// follow one another (each starts where the previous ended, from 0) and stay in `data`:
/// checked, so that the slices handed out never overlap.
pub(crate) fn par_ranges_mut<T: Send>(data: &mut [T], ranges: &[(usize, usize)], f: impl Fn(usize, &mut [T]) + Sync + Send) {
    let mut at = 0;
    for &(a, b) in ranges {
        assert!(a == at && b >= a, "ranges must be consecutive");
        at = b;
    }
    assert!(at <= data.len(), "ranges run past the buffer");
    let base = Base(data.as_mut_ptr());
    ranges.par_iter().enumerate().for_each(|(k, &(a, b))| {
        // Safety: [a, b) lies in `data` and no two ranges overlap (checked above), and `data`
        // stays mutably borrowed until every task has finished.
        let part = unsafe { std::slice::from_raw_parts_mut(base.get().add(a), b - a) };
        f(k, part);
    });
}

#[cfg(test)]
mod tests {
    #[test]
    fn each_range_gets_its_own_slice() {
        let mut v = vec![0usize; 10];
        super::par_ranges_mut(&mut v, &[(0, 3), (3, 3), (3, 10)], |k, s| s.iter_mut().for_each(|x| *x = k + 1));
        assert_eq!(v, [1, 1, 1, 3, 3, 3, 3, 3, 3, 3]);
    }

    #[test]
    #[should_panic(expected = "consecutive")]
    fn overlapping_ranges_are_refused() {
        let mut v = vec![0u8; 4];
        super::par_ranges_mut(&mut v, &[(0, 3), (2, 4)], |_, _| {});
    }
}
