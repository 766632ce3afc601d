//! The `[rt]` table: what real-time scheduling the cycle thread asks the kernel for. Data only;
//! `driver::rt` applies it (and says which setting the system refused and why). Here so that
//! the configuration schema depends on nothing else of urcan's.

use serde::{Deserialize, Serialize};

/// Real-time settings of the cycle thread (`urcan run`) and of `urcan emulate`'s loop.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtConfig {
    /// Ask for the settings below without `--rt` on the command line.
    pub enabled: bool,
    /// SCHED_FIFO priority, 1..=99 (80: what `cyclictest -p 80` measures a machine at, above
    /// the kernel's threaded interrupt handlers at 50 on PREEMPT_RT).
    pub priority: u8,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page fault in the cycle once it runs.
    pub lock_memory: bool,
    /// Stack touched before the cycle starts, KiB, so that its pages are resident (and, with
    /// `lock_memory`, locked) before the first SYNC. 0: none.
    pub prefault_stack_kib: u32,
    /// CPUs the cycle thread is pinned to (empty: wherever the scheduler puts it). On a real
    /// arm, cores isolated from the rest of the system (`isolcpus=`, `nohz_full=`).
    pub cpus: Vec<usize>,
}

/// Largest stack prefault accepted, KiB: the thread's stack is sized for it.
pub const MAX_PREFAULT_STACK_KIB: u32 = 64 * 1024;

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            priority: 80,
            lock_memory: true,
            prefault_stack_kib: 512,
            cpus: Vec::new(),
        }
    }
}

impl RtConfig {
    /// True when nothing differs from the defaults (the table is left out when written).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The first value out of range: (key, value, rule).
    pub fn check(&self) -> Result<(), (&'static str, String, &'static str)> {
        if !(1..=99).contains(&self.priority) {
            return Err((
                "rt.priority",
                self.priority.to_string(),
                "must be a SCHED_FIFO priority, 1..=99",
            ));
        }
        if self.prefault_stack_kib > MAX_PREFAULT_STACK_KIB {
            return Err((
                "rt.prefault_stack_kib",
                self.prefault_stack_kib.to_string(),
                "must be <= 65536 KiB",
            ));
        }
        if let Some(c) = self.cpus.iter().find(|&&c| c >= 1024) {
            return Err((
                "rt.cpus",
                c.to_string(),
                "must be a CPU number below 1024 (the kernel's cpu_set_t)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_out_of_range_values_are_named() {
        assert!(RtConfig::default().check().is_ok());
        let bad = RtConfig {
            priority: 0,
            ..RtConfig::default()
        };
        assert_eq!(bad.check().unwrap_err().0, "rt.priority");
        let bad = RtConfig {
            cpus: vec![0, 4096],
            ..RtConfig::default()
        };
        assert_eq!(bad.check().unwrap_err().1, "4096");
        let bad = RtConfig {
            prefault_stack_kib: 1 << 20,
            ..RtConfig::default()
        };
        assert_eq!(bad.check().unwrap_err().0, "rt.prefault_stack_kib");
    }

    #[test]
    fn parses_a_table() {
        let c: RtConfig = toml::from_str("enabled = true\npriority = 90\ncpus = [1]").unwrap();
        assert_eq!(c.priority, 90);
        assert_eq!(c.cpus, [1]);
        assert!(c.lock_memory);
        assert!(toml::from_str::<RtConfig>("prio = 3").is_err());
    }
}
