//! Operating-system settings for the control thread: real-time scheduling
//! (`SCHED_FIFO`), locked memory (`mlockall`) and the timer slack, each
//! with an error that names the setting refused and how to allow it.
//!
//! The only unsafe code of the node: three libc calls with plain-data
//! arguments, each checked for its error.
#![allow(unsafe_code)]

use std::io;

/// A real-time setting the operating system refused.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    #[error(
        "--realtime-priority {priority}: SCHED_FIFO priorities run from {min} to {max} here; pick one in that range (50 suits a control loop beside IRQ threads at 50+)"
    )]
    PriorityRange { priority: i32, min: i32, max: i32 },
    #[error(
        "--realtime-priority {priority}: the system refused SCHED_FIFO ({source}); allow it with CAP_SYS_NICE (setcap cap_sys_nice+ep openarm-node), an rtprio limit (`@robot - rtprio 90` in /etc/security/limits.conf, LimitRTPRIO=90 in a systemd unit), or a container run with --cap-add SYS_NICE; or run without the option"
    )]
    Priority { priority: i32, source: io::Error },
    #[error(
        "--lock-memory: the locked-memory limit is {limit} and the node lacks CAP_IPC_LOCK; with every future allocation locked, one past the limit would fail. Raise it (`ulimit -l unlimited`, `@robot - memlock unlimited` in /etc/security/limits.conf, LimitMEMLOCK=infinity in a systemd unit) or run without the option"
    )]
    MemlockLimit { limit: String },
    #[error(
        "--lock-memory: mlockall refused ({source}); raise the locked-memory limit or grant CAP_IPC_LOCK, or run without the option"
    )]
    LockMemory { source: io::Error },
    #[error("the system refused to set a thread back to ordinary scheduling ({source})")]
    Ordinary { source: io::Error },
}

/// Linux capability numbers (linux/capability.h).
const CAP_IPC_LOCK: u32 = 14;

/// Whether this process holds `cap` in its effective set (/proc/self/status).
fn has_capability(cap: u32) -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        })
        .is_some_and(|mask| mask & (1 << cap) != 0)
}

/// Set the calling thread to `SCHED_FIFO` at `priority`.
pub fn set_current_thread_fifo(priority: i32) -> Result<(), RealtimeError> {
    // SAFETY: plain integer queries.
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if priority < min || priority > max {
        return Err(RealtimeError::PriorityRange { priority, min, max });
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` lives across the call; pthread_self() is the calling
    // thread's valid handle.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(RealtimeError::Priority {
            priority,
            source: io::Error::from_raw_os_error(rc),
        });
    }
    Ok(())
}

/// Set the calling thread back to ordinary scheduling (`SCHED_OTHER`).
pub fn set_current_thread_ordinary() -> Result<(), RealtimeError> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `set_current_thread_fifo`.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
    if rc != 0 {
        return Err(RealtimeError::Ordinary {
            source: io::Error::from_raw_os_error(rc),
        });
    }
    Ok(())
}

/// Run `f` with the calling thread at `SCHED_FIFO` `priority`, then back
/// to ordinary scheduling: the threads `f` starts inherit the priority
/// (Linux's default for new threads), the caller does not keep it.
pub fn spawning_at_fifo<T>(priority: i32, f: impl FnOnce() -> T) -> Result<T, RealtimeError> {
    set_current_thread_fifo(priority)?;
    let out = f();
    set_current_thread_ordinary()?;
    Ok(out)
}

/// Whether `SCHED_FIFO` at `priority` is allowed, tried on a thread of its
/// own that ends right after (so nothing else of the process changes):
/// the node checks before it enables any motor.
pub fn probe_fifo(priority: i32) -> Result<(), RealtimeError> {
    std::thread::Builder::new()
        .name("realtime-probe".into())
        .spawn(move || set_current_thread_fifo(priority))
        .map_err(|source| RealtimeError::Priority { priority, source })?
        .join()
        .unwrap_or_else(|_| {
            Err(RealtimeError::Priority {
                priority,
                source: io::Error::other("the probe thread panicked"),
            })
        })
}

/// Lock every page of the process, now and later (`MCL_CURRENT |
/// MCL_FUTURE`): the loop never waits on a page fault to disk. Refused
/// unless the limit is unlimited or the process holds CAP_IPC_LOCK, since
/// past a finite limit later allocations would fail.
pub fn lock_memory() -> Result<(), RealtimeError> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `limit` is a valid out-pointer for the call.
    let rc = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut limit) };
    let unlimited = rc == 0 && limit.rlim_cur == libc::RLIM_INFINITY;
    if !unlimited && !has_capability(CAP_IPC_LOCK) {
        let limit = if rc == 0 {
            format!("{} KiB", limit.rlim_cur / 1024)
        } else {
            "unknown".to_owned()
        };
        return Err(RealtimeError::MemlockLimit { limit });
    }
    // SAFETY: flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(RealtimeError::LockMemory {
            source: io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// Set the calling thread's timer slack to 1 ns (Linux's default is 50 µs
/// for ordinary threads, by which a sleep may overshoot). Best effort: no
/// permission is needed, and a kernel that refuses leaves the default.
pub fn tighten_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes an integer argument.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_priority_outside_fifos_range_is_refused_with_the_range() {
        let err = set_current_thread_fifo(1000).unwrap_err();
        assert!(
            matches!(err, RealtimeError::PriorityRange { priority: 1000, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("from 1 to 99"), "{err}");
    }

    #[test]
    fn threads_started_inside_spawning_at_fifo_inherit_it_and_the_caller_does_not_keep_it() {
        let Ok(child_policy) = std::thread::spawn(|| {
            spawning_at_fifo(10, || {
                std::thread::spawn(|| {
                    // SAFETY: a query of the calling thread.
                    unsafe { libc::sched_getscheduler(0) }
                })
                .join()
                .unwrap()
            })
            .map(|policy| {
                // SAFETY: as above.
                (policy, unsafe { libc::sched_getscheduler(0) })
            })
        })
        .join()
        .unwrap() else {
            return; // Not allowed here: the probe test covers the refusal.
        };
        assert_eq!(child_policy, (libc::SCHED_FIFO, libc::SCHED_OTHER));
    }

    #[test]
    fn the_probe_says_the_same_as_setting_and_leaves_this_thread_as_it_was() {
        // SAFETY: a query of the calling thread.
        let before = unsafe { libc::sched_getscheduler(0) };
        let probed = probe_fifo(10);
        // SAFETY: as above.
        assert_eq!(unsafe { libc::sched_getscheduler(0) }, before);
        // Where the system allows it (root, CAP_SYS_NICE) the probe passes;
        // elsewhere it names the fix. Either way, a thread of its own agrees.
        let direct = std::thread::spawn(|| set_current_thread_fifo(10)).join().unwrap();
        assert_eq!(probed.is_ok(), direct.is_ok(), "{probed:?} against {direct:?}");
        if let Err(e) = probed {
            assert!(e.to_string().contains("CAP_SYS_NICE"), "{e}");
        }
    }
}
