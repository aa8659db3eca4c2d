//! What the multi-process tests share across test processes (cargo test runs a binary's tests
//! as threads, cargo nextest each test as a process, and two checkouts may test at once): the
//! `ROS_DOMAIN_ID`s and the CPU. Both are `flock(2)`s on files in `/tmp/mas-tests/`, released
//! by the kernel when their holder exits, however it exits.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::PathBuf;

/// The highest `ROS_DOMAIN_ID` the tests use: the example security configuration (governance
/// and permissions) grants domains 0-230, and 7400 + 250 d + 11 + 2 p stays a port beyond that.
pub const MAX_DOMAIN: u32 = 230;
/// The lowest one handed out: 1-9 are for tests outside this crate (msgs/node/tests/dds_pubsub.rs
/// uses 3-5), 0 is ROS 2's default, where a user's own nodes run.
pub const MIN_DOMAIN: u32 = 10;

fn lock_dir() -> PathBuf {
    let d = std::env::temp_dir().join("mas-tests");
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
    d
}

fn open(name: &str) -> File {
    let p = lock_dir().join(name);
    File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// flock(2) `op` on `f`; false when `LOCK_NB` and held elsewhere.
fn flock(f: &File, op: i32) -> bool {
    loop {
        // SAFETY: flock on a descriptor we own.
        if unsafe { libc::flock(f.as_raw_fd(), op) } == 0 {
            return true;
        }
        let e = std::io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EINTR) => continue,
            Some(libc::EWOULDBLOCK) if op & libc::LOCK_NB != 0 => return false,
            _ => panic!("flock: {e}"),
        }
    }
}

/// A `ROS_DOMAIN_ID` no other test process on this machine holds: the first free one from
/// `base` on (wrapping to [`MIN_DOMAIN`] after [`MAX_DOMAIN`]). It stays this process's until it exits, so a
/// domain is never reused while the nodes of the test that had it might linger.
pub fn claim_domain(base: u32) -> u32 {
    static HELD: std::sync::Mutex<Vec<File>> = std::sync::Mutex::new(Vec::new());
    let mut held = HELD.lock().unwrap_or_else(|e| e.into_inner());
    let n = MAX_DOMAIN - MIN_DOMAIN + 1;
    let first = base.clamp(MIN_DOMAIN, MAX_DOMAIN) - MIN_DOMAIN;
    for i in 0..n {
        let d = MIN_DOMAIN + (first + i) % n;
        let f = open(&format!("domain-{d}.lock"));
        if flock(&f, libc::LOCK_EX | libc::LOCK_NB) {
            held.push(f);
            return d;
        }
    }
    panic!("every ROS_DOMAIN_ID {MIN_DOMAIN}..={MAX_DOMAIN} is held by a test process");
}

/// The machine's CPU, shared by the tests' groups of processes or held by one real-time test.
/// A real-time test that waits is let in before new shares (the turnstile), so it cannot starve.
pub struct CpuLock {
    _main: File,
}

/// Waits until no other test's processes run on this machine, and keeps them waiting while the
/// lock lives.
pub fn cpu_exclusive() -> CpuLock {
    exclusive("cpu")
}

/// A share of the CPU for one test's processes: waits while a real-time test runs or waits.
/// `again`: the caller already holds a share, so it does not queue behind a waiting
/// exclusive holder (who waits for that share: it would never come).
pub fn cpu_shared(again: bool) -> CpuLock {
    shared("cpu", again)
}

fn exclusive(name: &str) -> CpuLock {
    let turnstile = open(&format!("{name}.turnstile"));
    flock(&turnstile, libc::LOCK_EX);
    let main = open(&format!("{name}.lock"));
    flock(&main, libc::LOCK_EX);
    CpuLock { _main: main }
}

fn shared(name: &str, again: bool) -> CpuLock {
    let turnstile = (!again).then(|| open(&format!("{name}.turnstile")));
    if let Some(t) = &turnstile {
        flock(t, libc::LOCK_EX);
    }
    let main = open(&format!("{name}.lock"));
    flock(&main, libc::LOCK_SH);
    CpuLock { _main: main }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_claimed_domain_is_not_claimed_again_and_stays_in_range() {
        let a = claim_domain(MAX_DOMAIN);
        let b = claim_domain(MAX_DOMAIN);
        assert_ne!(a, b);
        for d in [a, b] {
            assert!((MIN_DOMAIN..=MAX_DOMAIN).contains(&d), "{d}");
            // held: another descriptor (as another process would) cannot take it
            assert!(
                !flock(&open(&format!("domain-{d}.lock")), libc::LOCK_EX | libc::LOCK_NB),
                "{d}"
            );
        }
    }

    #[test]
    fn an_exclusive_holder_keeps_shares_out_until_it_is_dropped() {
        // a lock of its own: the tests' real CPU lock may be held by running tests
        let alone = exclusive("cpu-selftest");
        let main = open("cpu-selftest.lock");
        assert!(!flock(&main, libc::LOCK_SH | libc::LOCK_NB), "a share while exclusive");
        drop(alone);
        let share = shared("cpu-selftest", false);
        let again = shared("cpu-selftest", true);
        assert!(flock(&main, libc::LOCK_SH | libc::LOCK_NB), "shares coexist");
        let other = open("cpu-selftest.lock");
        assert!(!flock(&other, libc::LOCK_EX | libc::LOCK_NB), "exclusive while shared");
        drop((share, again));
        flock(&main, libc::LOCK_UN);
        assert!(
            flock(&other, libc::LOCK_EX | libc::LOCK_NB),
            "exclusive once every share is gone"
        );
    }
}
