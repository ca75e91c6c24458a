//! Per-thread reuse of the large byte buffers each extraction needs (pyramid levels, smoothed
//! images): allocating ~3 MB of fresh zeroed memory per frame cost page faults and memsets.
//! Buffers handed out keep whatever they held before; every user overwrites all of it.

use std::cell::RefCell;

const MAX_POOLED: usize = 48;

thread_local! {
    static POOL: RefCell<Vec<Vec<u8>>> = const { RefCell::new(Vec::new()) };
}

/// A buffer of `len` bytes whose contents are unspecified (but initialised).
pub fn take(len: usize) -> Vec<u8> {
    let reused = POOL.with(|p| {
        let mut pool = p.borrow_mut();
        // Prefer a buffer that is already large enough: truncating it writes nothing.
        let pos = pool.iter().position(|b| b.capacity() >= len);
        pos.map(|i| pool.swap_remove(i))
    });
    match reused {
        Some(mut b) => {
            if b.len() >= len {
                b.truncate(len);
            } else {
                b.resize(len, 0);
            }
            b
        }
        None => vec![0; len],
    }
}

/// Give a buffer back for later [`take`]s on this thread.
pub fn give(buffer: Vec<u8>) {
    POOL.with(|p| {
        let mut pool = p.borrow_mut();
        if pool.len() < MAX_POOLED {
            pool.push(buffer);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_come_back_with_the_asked_length() {
        let a = take(1000);
        assert_eq!(a.len(), 1000);
        give(a);
        let b = take(300);
        assert_eq!(b.len(), 300);
        assert!(b.capacity() >= 1000, "reused");
        give(b);
        let c = take(5000);
        assert_eq!(c.len(), 5000);
    }
}
