//! How the per-step contact lists keep their memory: a list refilled every step keeps the
//! capacity of its largest step, and `Vec`'s doubling leaves up to twice that. On the 3D
//! benchmark the lists held 2.1 KiB per sphere at the end where 1.0 KiB was in use. So each
//! list, once refilled, gives back what exceeds half again its length, and starts the next
//! fill with an eighth of room to grow before it would double.

/// Room kept above the length after a fill: an eighth, and a few entries for small lists.
fn room(len: usize) -> usize {
    len / 8 + 16
}

/// Empty `v` for a refill of about its current length.
pub(crate) fn clear_for_refill<T>(v: &mut Vec<T>) {
    let want = v.len() + room(v.len());
    v.clear();
    v.reserve_exact(want);
}

/// After a refill: give back the capacity beyond half again the length (the hysteresis keeps a
/// list whose length wobbles from reallocating every step).
pub(crate) fn trim_after_refill<T>(v: &mut Vec<T>) {
    let len = v.len();
    if v.capacity() > len + len / 2 + 2 * room(0) {
        v.shrink_to(len + room(len));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_list_that_shrank_gives_its_memory_back_and_a_steady_one_keeps_it() {
        let mut v: Vec<u64> = (0..10_000).collect();
        clear_for_refill(&mut v);
        assert!(v.capacity() >= 10_000 + 1250);
        v.extend(0..4000);
        trim_after_refill(&mut v);
        assert!(
            v.capacity() >= 4000 && v.capacity() <= 4000 + 500 + 16,
            "{}",
            v.capacity()
        );
        // A steady length: no reallocation from step to step.
        let cap = v.capacity();
        for _ in 0..3 {
            clear_for_refill(&mut v);
            v.extend(0..4000);
            trim_after_refill(&mut v);
            assert_eq!(v.capacity(), cap);
        }
    }

    #[test]
    fn growth_beyond_the_room_is_trimmed_back() {
        let mut v: Vec<u64> = Vec::new();
        clear_for_refill(&mut v);
        v.extend(0..1000);
        trim_after_refill(&mut v);
        assert!(v.capacity() <= 1000 + 125 + 16, "{}", v.capacity());
    }
}
