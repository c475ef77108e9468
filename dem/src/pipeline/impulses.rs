//! Stage 4 of a step: keep this step's impulses for the next step's warm start. Every contact
//! with a non-zero impulse is stored under its key, sorted, so the next contact update finds a
//! persisting contact's impulses by its pair (or wall and disc).

use crate::candidates::StripContacts;
use crate::contact::{StoredImpulse, WallContact};

/// Replace `stored` by the impulses of this step's contacts (disc pairs of every strip, then
/// wall contacts of every strip, then the pistons), sorted by key. `sort_buffer` and `counts`
/// are scratch; `n` is the number of discs.
pub(crate) fn store(
    strips: &[StripContacts],
    pistons: &[WallContact],
    n: usize,
    stored: &mut Vec<StoredImpulse>,
    sort_buffer: &mut Vec<StoredImpulse>,
    counts: &mut Vec<u32>,
) {
    stored.clear();
    for s in strips {
        for c in s.interior.iter().chain(&s.boundary) {
            let pn = c.pn - c.shift;
            if pn != 0.0 || c.pt != 0.0 || c.mr != 0.0 {
                stored.push(StoredImpulse {
                    key: c.key,
                    normal: pn,
                    tangential: c.pt,
                    rolling: c.mr,
                });
            }
        }
    }
    for c in strips.iter().flat_map(|s| &s.walls).chain(pistons) {
        let pn = c.pn - c.shift;
        if pn != 0.0 || c.pt != 0.0 || c.mr != 0.0 {
            stored.push(StoredImpulse {
                key: c.key,
                normal: pn,
                tangential: c.pt,
                rolling: c.mr,
            });
        }
    }
    // The impulse index was only needed by the contact update: its buffer counts the sort
    // (the next step indexes the sorted impulses afresh).
    sort_by_key_buckets(stored, sort_buffer, counts, n);
}

/// Sort impulses by key in O(m): a counting sort by the key's high half (the lower disc of a
/// pair; every wall key lands in the last bucket), then each small bucket by the full key. The
/// keys are unique, so this is exactly the order a comparison sort gives.
fn sort_by_key_buckets(
    v: &mut Vec<StoredImpulse>,
    buffer: &mut Vec<StoredImpulse>,
    counts: &mut Vec<u32>,
    n: usize,
) {
    let bucket = |p: &StoredImpulse| ((p.key >> 32) as usize).min(n);
    counts.clear();
    counts.resize(n + 2, 0);
    for p in v.iter() {
        counts[bucket(p) + 1] += 1;
    }
    for b in 0..=n {
        counts[b + 1] += counts[b];
    }
    buffer.clear();
    buffer.resize(
        v.len(),
        StoredImpulse {
            key: 0,
            normal: 0.0,
            tangential: 0.0,
            rolling: 0.0,
        },
    );
    for p in v.iter() {
        let b = bucket(p);
        buffer[counts[b] as usize] = *p;
        counts[b] += 1;
    }
    // counts[b] is now the end of bucket b (and the start of b + 1).
    let mut start = 0;
    for b in 0..=n {
        let end = counts[b] as usize;
        if end - start > 1 {
            buffer[start..end].sort_unstable_by_key(|p| p.key);
        }
        start = end;
    }
    std::mem::swap(v, buffer);
}
