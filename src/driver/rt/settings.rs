//! The real-time settings of `[rt]` ([`crate::config::rt::RtConfig`]), applied to the calling
//! thread: CPU affinity, SCHED_FIFO at a priority, `mlockall(MCL_CURRENT | MCL_FUTURE)`, a
//! pre-faulted stack. Each is applied when the system permits it; when it does not, the
//! [`Outcome`] says which setting was refused and why (the rtprio limit, a missing capability,
//! a container, a cpuset), so that a cycle without real-time scheduling is never mistaken for
//! one with it. The explanation is a pure function of the error and of the process's
//! [`Privileges`] ([`explain_refusal`]), read once from the kernel.

use crate::config::rt::RtConfig;

/// `CAP_IPC_LOCK`: lock memory beyond RLIMIT_MEMLOCK.
const CAP_IPC_LOCK: u32 = 14;
/// `CAP_SYS_NICE`: real-time priorities beyond RLIMIT_RTPRIO.
const CAP_SYS_NICE: u32 = 23;

/// One real-time setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Setting {
    /// SCHED_FIFO at a priority.
    Fifo(u8),
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    LockMemory,
    /// Pinning the thread to CPUs.
    Affinity,
    /// Touching the stack before the cycle.
    PrefaultStack(u32),
}

impl std::fmt::Display for Setting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Fifo(p) => write!(f, "SCHED_FIFO priority {p}"),
            Self::LockMemory => f.write_str("mlockall(MCL_CURRENT|MCL_FUTURE)"),
            Self::Affinity => f.write_str("CPU affinity"),
            Self::PrefaultStack(k) => write!(f, "stack prefault {k} KiB"),
        }
    }
}

/// What became of one setting.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// In force (`detail`: e.g. the CPUs).
    Applied {
        /// The setting.
        setting: Setting,
        /// What exactly is in force.
        detail: String,
    },
    /// Refused by the system (or not attempted because it would fail later, see
    /// [`explain_lock_limit`]), and why.
    Refused {
        /// The setting.
        setting: Setting,
        /// Why, with what to change.
        why: String,
    },
}

impl Outcome {
    /// True if the setting was refused.
    pub fn refused(&self) -> bool {
        matches!(self, Self::Refused { .. })
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Applied { setting, detail } if detail.is_empty() => {
                write!(f, "rt: {setting}: applied")
            }
            Self::Applied { setting, detail } => write!(f, "rt: {setting}: applied ({detail})"),
            Self::Refused { setting, why } => write!(f, "rt: {setting}: refused: {why}"),
        }
    }
}

/// What the process may do, as far as real-time settings go.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Privileges {
    /// RLIMIT_RTPRIO's soft limit (`None`: unlimited).
    pub rtprio: Option<u64>,
    /// RLIMIT_MEMLOCK's soft limit, bytes (`None`: unlimited).
    pub memlock: Option<u64>,
    /// The effective capability set has CAP_SYS_NICE.
    pub cap_sys_nice: bool,
    /// ... and CAP_IPC_LOCK.
    pub cap_ipc_lock: bool,
    /// The process runs in a container (which marker said so).
    pub container: Option<&'static str>,
    /// The CPUs the process may run on (its affinity mask: a cpuset or taskset narrows it).
    pub allowed_cpus: Vec<usize>,
}

/// Whether `CapEff:` of /proc/self/status has capability `bit`.
fn has_cap(status: &str, bit: u32) -> bool {
    status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .is_some_and(|caps| caps & (1 << bit) != 0)
}

/// A soft limit: `None` for RLIM_INFINITY.
fn soft_limit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `r` is a valid rlimit to write to.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return Some(0);
    }
    (r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur)
}

/// The container marker, if any: docker's and podman's files, or a container runtime's name in
/// the cgroup of process 1.
fn container_marker() -> Option<&'static str> {
    if std::path::Path::new("/.dockerenv").exists() {
        return Some("/.dockerenv");
    }
    if std::path::Path::new("/run/.containerenv").exists() {
        return Some("/run/.containerenv");
    }
    let cg = std::fs::read_to_string("/proc/1/cgroup").unwrap_or_default();
    ["docker", "kubepods", "lxc", "containerd"]
        .into_iter()
        .find(|m| cg.contains(m))
}

/// The calling thread's affinity mask.
fn affinity() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is the empty set; sched_getaffinity writes at most its size.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if r != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

impl Privileges {
    /// Read from the kernel (the process's limits, capabilities, affinity).
    pub fn read() -> Self {
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        Self {
            rtprio: soft_limit(libc::RLIMIT_RTPRIO),
            memlock: soft_limit(libc::RLIMIT_MEMLOCK),
            cap_sys_nice: has_cap(&status, CAP_SYS_NICE),
            cap_ipc_lock: has_cap(&status, CAP_IPC_LOCK),
            container: container_marker(),
            allowed_cpus: affinity(),
        }
    }
}

/// A limit for a message: a number, or "unlimited".
fn limit(v: Option<u64>) -> String {
    v.map_or_else(|| "unlimited".to_owned(), |n| n.to_string())
}

/// Why the kernel refused `setting` with `errno`, given `p`: the cause and what to change.
pub fn explain_refusal(setting: Setting, errno: i32, p: &Privileges) -> String {
    let os = std::io::Error::from_raw_os_error(errno);
    let container = p.container.map_or(String::new(), |m| {
        format!("; in a container ({m}): it needs --cap-add=SYS_NICE --ulimit rtprio=99")
    });
    match setting {
        Setting::Fifo(prio) if errno == libc::EPERM => {
            if !p.cap_sys_nice && p.rtprio.is_some_and(|l| l < u64::from(prio)) {
                format!(
                    "RLIMIT_RTPRIO is {} (priority {prio} needs at least {prio}) and there is \
                     no CAP_SYS_NICE: raise the user's rtprio limit (limits.conf: \
                     `@realtime - rtprio 99`){container} ({os})",
                    limit(p.rtprio)
                )
            } else {
                // Permitted by the limit or the capability, refused all the same: the cgroup
                // has no real-time runtime (CONFIG_RT_GROUP_SCHED, cpu.rt_runtime_us = 0).
                format!(
                    "permitted by {} but refused by the kernel: the process's cgroup grants no \
                     real-time runtime (cpu.rt_runtime_us){container} ({os})",
                    if p.cap_sys_nice {
                        "CAP_SYS_NICE".to_owned()
                    } else {
                        format!("RLIMIT_RTPRIO {}", limit(p.rtprio))
                    }
                )
            }
        }
        Setting::LockMemory if errno == libc::EPERM || errno == libc::ENOMEM => format!(
            "RLIMIT_MEMLOCK is {} bytes{}: raise the memlock limit (limits.conf: \
             `@realtime - memlock unlimited`){} ({os})",
            limit(p.memlock),
            if p.cap_ipc_lock {
                ""
            } else {
                " and there is no CAP_IPC_LOCK"
            },
            p.container.map_or(String::new(), |m| format!(
                "; in a container ({m}): --ulimit memlock=-1"
            )),
        ),
        Setting::Affinity if errno == libc::EINVAL => format!(
            "the CPUs asked for are not among those the process may use {:?} (cpuset, \
             taskset, or fewer CPUs) ({os})",
            p.allowed_cpus
        ),
        _ => format!("{os}"),
    }
}

/// Why `mlockall` is not attempted: with MCL_FUTURE, every later allocation beyond
/// RLIMIT_MEMLOCK would fail (and abort the process), so a finite limit without CAP_IPC_LOCK
/// is refused before the call instead of failing in the middle of a run.
pub fn explain_lock_limit(p: &Privileges) -> Option<String> {
    if p.cap_ipc_lock || p.memlock.is_none() {
        return None;
    }
    Some(format!(
        "RLIMIT_MEMLOCK is {} bytes and there is no CAP_IPC_LOCK: with MCL_FUTURE every \
         allocation past the limit would fail, so urcan does not lock; raise the memlock limit \
         to unlimited (limits.conf: `@realtime - memlock unlimited`){}",
        limit(p.memlock),
        p.container.map_or(String::new(), |m| format!(
            "; in a container ({m}): --ulimit memlock=-1"
        ))
    ))
}

/// Why CPUs `asked` cannot be had, before asking the kernel (the mask is known).
pub fn explain_cpus(asked: &[usize], p: &Privileges) -> Option<String> {
    let missing: Vec<usize> = asked
        .iter()
        .copied()
        .filter(|c| !p.allowed_cpus.contains(c))
        .collect();
    (!missing.is_empty()).then(|| {
        format!(
            "CPUs {missing:?} are not among those the process may use {:?} (cpuset, taskset, \
             or fewer CPUs)",
            p.allowed_cpus
        )
    })
}

/// The last OS error's number.
fn errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

fn pin(cpus: &[usize], p: &Privileges) -> Outcome {
    let setting = Setting::Affinity;
    if let Some(why) = explain_cpus(cpus, p) {
        return Outcome::Refused { setting, why };
    }
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET stays within CPU_SETSIZE (checked
    // by the config: CPUs < 1024).
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    let r = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if r == 0 {
        Outcome::Applied {
            setting,
            detail: format!("CPUs {cpus:?}"),
        }
    } else {
        Outcome::Refused {
            setting,
            why: explain_refusal(setting, errno(), p),
        }
    }
}

fn fifo(priority: u8, p: &Privileges) -> Outcome {
    let setting = Setting::Fifo(priority);
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: the calling thread's own handle and a valid sched_param.
    let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if r == 0 {
        Outcome::Applied {
            setting,
            detail: String::new(),
        }
    } else {
        // pthread_setschedparam returns the error number instead of setting errno.
        Outcome::Refused {
            setting,
            why: explain_refusal(setting, r, p),
        }
    }
}

fn lock(p: &Privileges) -> Outcome {
    let setting = Setting::LockMemory;
    if let Some(why) = explain_lock_limit(p) {
        return Outcome::Refused { setting, why };
    }
    // SAFETY: plain syscall.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        Outcome::Applied {
            setting,
            detail: String::new(),
        }
    } else {
        Outcome::Refused {
            setting,
            why: explain_refusal(setting, errno(), p),
        }
    }
}

/// Touches `kib` KiB of the stack below the caller, so that the pages the cycle will use are
/// resident before it starts (and locked, after `mlockall`).
#[inline(never)]
fn touch_stack(kib: u32) {
    const CHUNK: usize = 16 * 1024;
    #[inline(never)]
    fn touch(chunks: u32) {
        let mut page = [0u8; CHUNK];
        std::hint::black_box(&mut page);
        if chunks > 1 {
            touch(chunks - 1);
        }
        std::hint::black_box(&page);
    }
    let chunks = (kib as usize * 1024).div_ceil(CHUNK) as u32;
    if chunks > 0 {
        touch(chunks);
    }
}

/// Applies `cfg` to the calling thread (affinity, SCHED_FIFO) and the process (`mlockall`),
/// in the order that makes each effective: pinned first (the priority then applies where the
/// thread runs), memory locked before the stack is touched (the touched pages stay locked).
pub fn apply(cfg: &RtConfig) -> Vec<Outcome> {
    let p = Privileges::read();
    let mut out = Vec::new();
    if !cfg.cpus.is_empty() {
        out.push(pin(&cfg.cpus, &p));
    }
    out.push(fifo(cfg.priority, &p));
    if cfg.lock_memory {
        out.push(lock(&p));
    }
    if cfg.prefault_stack_kib > 0 {
        touch_stack(cfg.prefault_stack_kib);
        out.push(Outcome::Applied {
            setting: Setting::PrefaultStack(cfg.prefault_stack_kib),
            detail: String::new(),
        });
    }
    out
}

/// Logs each outcome: an applied setting as info, a refused one as a warning (one line each).
pub fn report(outcomes: &[Outcome]) {
    for o in outcomes {
        if o.refused() {
            tracing::warn!("{o}");
        } else {
            tracing::info!("{o}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unprivileged() -> Privileges {
        Privileges {
            rtprio: Some(0),
            memlock: Some(8 << 20),
            cap_sys_nice: false,
            cap_ipc_lock: false,
            container: None,
            allowed_cpus: vec![0, 1],
        }
    }

    #[test]
    fn a_refused_priority_names_the_rtprio_limit() {
        let line = Outcome::Refused {
            setting: Setting::Fifo(80),
            why: explain_refusal(Setting::Fifo(80), libc::EPERM, &unprivileged()),
        }
        .to_string();
        assert!(
            line.starts_with("rt: SCHED_FIFO priority 80: refused: "),
            "{line}"
        );
        assert!(line.contains("RLIMIT_RTPRIO is 0"), "{line}");
        assert!(line.contains("no CAP_SYS_NICE"), "{line}");
        assert!(!line.contains("container"), "{line}");
    }

    #[test]
    fn a_refusal_in_a_container_says_so() {
        let p = Privileges {
            container: Some("/.dockerenv"),
            ..unprivileged()
        };
        let why = explain_refusal(Setting::Fifo(80), libc::EPERM, &p);
        assert!(why.contains("in a container (/.dockerenv)"), "{why}");
        assert!(why.contains("--cap-add=SYS_NICE"), "{why}");
    }

    #[test]
    fn a_refusal_despite_the_capability_blames_the_cgroup() {
        let p = Privileges {
            cap_sys_nice: true,
            ..unprivileged()
        };
        let why = explain_refusal(Setting::Fifo(80), libc::EPERM, &p);
        assert!(why.contains("permitted by CAP_SYS_NICE"), "{why}");
        assert!(why.contains("cpu.rt_runtime_us"), "{why}");
        // A limit high enough without the capability: the same cause.
        let p = Privileges {
            rtprio: Some(99),
            ..unprivileged()
        };
        let why = explain_refusal(Setting::Fifo(80), libc::EPERM, &p);
        assert!(why.contains("permitted by RLIMIT_RTPRIO 99"), "{why}");
    }

    #[test]
    fn memory_is_not_locked_under_a_finite_limit_without_the_capability() {
        let why = explain_lock_limit(&unprivileged()).expect("refused");
        assert!(why.contains("RLIMIT_MEMLOCK is 8388608 bytes"), "{why}");
        assert!(why.contains("no CAP_IPC_LOCK"), "{why}");
        for p in [
            Privileges {
                cap_ipc_lock: true,
                ..unprivileged()
            },
            Privileges {
                memlock: None,
                ..unprivileged()
            },
        ] {
            assert_eq!(explain_lock_limit(&p), None);
        }
        let why = explain_refusal(Setting::LockMemory, libc::ENOMEM, &unprivileged());
        assert!(why.contains("memlock unlimited"), "{why}");
    }

    #[test]
    fn cpus_outside_the_mask_are_named() {
        let why = explain_cpus(&[1, 3], &unprivileged()).expect("refused");
        assert!(why.starts_with("CPUs [3] are not among"), "{why}");
        assert!(why.contains("[0, 1]"), "{why}");
        assert_eq!(explain_cpus(&[0], &unprivileged()), None);
    }

    #[test]
    fn capabilities_are_read_from_the_status_text() {
        let status = "Name:\turcan\nCapEff:\t0000000000800000\n";
        assert!(has_cap(status, CAP_SYS_NICE));
        assert!(!has_cap(status, CAP_IPC_LOCK));
        assert!(!has_cap("CapEff:\tzz\n", CAP_SYS_NICE));
    }

    /// Applying reports every setting asked for, applied or refused with a reason, never
    /// silently: on this machine or any other.
    #[test]
    fn every_setting_asked_for_is_reported() {
        let cfg = RtConfig {
            enabled: true,
            cpus: vec![0],
            prefault_stack_kib: 64,
            // mlockall is process-wide: not in a test binary shared with other tests.
            lock_memory: false,
            ..RtConfig::default()
        };
        let out = std::thread::spawn(move || apply(&cfg)).join().unwrap();
        let settings: Vec<Setting> = out
            .iter()
            .map(|o| match o {
                Outcome::Applied { setting, .. } | Outcome::Refused { setting, .. } => *setting,
            })
            .collect();
        assert_eq!(
            settings,
            [
                Setting::Affinity,
                Setting::Fifo(80),
                Setting::PrefaultStack(64)
            ]
        );
        for o in &out {
            if let Outcome::Refused { why, .. } = o {
                assert!(!why.is_empty(), "{o}");
            }
        }
    }
}
