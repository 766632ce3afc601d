//! Master-side sequencer: which controlword moves a drive toward Operation enabled.
//!
//! It is a pure function of the last statusword (plus its own memory of what it sent, for
//! the fault-reset edge) so the bridge can call it once per SYNC with the statusword from
//! the TPDO and put the result into the RPDO. A fault reset needs a 0 → 1 edge of bit 7,
//! so from Fault it sends 0x0000 and then 0x0080, alternating until the drive leaves Fault.

use super::word::{controlword as cw, DriveState};
use crate::canopen::{Micros, Monotonic};

/// Where the sequence stands after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Still on the way; the drive's current state (`None` = undefined statusword).
    Pending(Option<DriveState>),
    /// The drive reports Operation enabled.
    Reached,
    /// The timeout elapsed without reaching Operation enabled; the controlword returned is
    /// still the one that would make progress, so the caller may keep trying or give up.
    TimedOut(Option<DriveState>),
}

/// The enable sequencer for one drive.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sequencer {
    timeout: Micros,
    started: Option<Monotonic>,
    last_sent: Option<u16>,
}

impl Sequencer {
    /// A sequencer that gives up after `timeout` µs without reaching Operation enabled
    /// (counted from the first step, restarted whenever the drive drops out of it).
    pub fn new(timeout: Micros) -> Self {
        Self {
            timeout,
            started: None,
            last_sent: None,
        }
    }

    /// Forgets progress and the last controlword (e.g. after the drive rebooted).
    pub fn reset(&mut self) {
        self.started = None;
        self.last_sent = None;
    }

    /// The controlword to send for `statusword`, and the progress.
    pub fn step(&mut self, statusword: u16, now: Monotonic) -> (u16, Progress) {
        let state = DriveState::from_statusword(statusword);
        let word = match state {
            Some(DriveState::SwitchOnDisabled) => cw::CMD_SHUTDOWN,
            Some(DriveState::ReadyToSwitchOn) => cw::CMD_SWITCH_ON,
            Some(DriveState::SwitchedOn) | Some(DriveState::OperationEnabled) => {
                cw::CMD_ENABLE_OPERATION
            }
            // Leaves Quick stop active for Switch on disabled whatever the option code.
            Some(DriveState::QuickStopActive) => cw::CMD_DISABLE_VOLTAGE,
            Some(DriveState::Fault) => {
                if self.last_sent == Some(cw::CMD_DISABLE_VOLTAGE) {
                    cw::CMD_FAULT_RESET
                } else {
                    cw::CMD_DISABLE_VOLTAGE
                }
            }
            // Not ready, fault reaction, undefined: wait with a command that is safe everywhere.
            Some(DriveState::NotReadyToSwitchOn) | Some(DriveState::FaultReactionActive) | None => {
                cw::CMD_DISABLE_VOLTAGE
            }
        };
        self.last_sent = Some(word);
        if state == Some(DriveState::OperationEnabled) {
            self.started = None;
            return (word, Progress::Reached);
        }
        let started = *self.started.get_or_insert(now);
        if now.saturating_since(started) >= self.timeout {
            (word, Progress::TimedOut(state))
        } else {
            (word, Progress::Pending(state))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::drive::{Drive, FaultReaction, QuickStopOption};
    use super::*;
    use proptest::prelude::*;

    /// An instant `us` µs after time 0.
    fn at(us: u64) -> Monotonic {
        Monotonic::from_micros(us)
    }

    #[test]
    fn controlwords_by_hand() {
        let mut s = Sequencer::new(400_000);
        assert_eq!(s.step(0x0250, at(0)).0, 0x0006);
        assert_eq!(s.step(0x0231, at(1)).0, 0x0007);
        assert_eq!(s.step(0x0233, at(2)).0, 0x000F);
        assert_eq!(s.step(0x0237, at(3)), (0x000F, Progress::Reached));
        assert_eq!(s.step(0x0217, at(4)).0, 0x0000);
        // Fault: 0x0000 first, then the 0x0080 edge, and again if the drive stays in Fault.
        let mut s = Sequencer::new(400_000);
        assert_eq!(s.step(0x0218, at(0)).0, 0x0000);
        assert_eq!(s.step(0x0218, at(1)).0, 0x0080);
        assert_eq!(s.step(0x0218, at(2)).0, 0x0000);
        assert_eq!(s.step(0x0218, at(3)).0, 0x0080);
        assert_eq!(s.step(0x0001, at(4)), (0x0000, Progress::Pending(None)));
    }

    #[test]
    fn timeout() {
        let mut s = Sequencer::new(400_000);
        assert_eq!(
            s.step(0x0000, at(1_000)).1,
            Progress::Pending(Some(DriveState::NotReadyToSwitchOn))
        );
        assert_eq!(
            s.step(0x0000, at(400_999)).1,
            Progress::Pending(Some(DriveState::NotReadyToSwitchOn))
        );
        assert_eq!(
            s.step(0x0000, at(401_000)).1,
            Progress::TimedOut(Some(DriveState::NotReadyToSwitchOn))
        );
        // Reaching the goal clears the clock; dropping out restarts it.
        assert_eq!(s.step(0x0027, at(500_000)).1, Progress::Reached);
        assert_eq!(
            s.step(0x0040, at(600_000)).1,
            Progress::Pending(Some(DriveState::SwitchOnDisabled))
        );
        assert_eq!(
            s.step(0x0040, at(999_999)).1,
            Progress::Pending(Some(DriveState::SwitchOnDisabled))
        );
    }

    /// Events that move a simulated drive into arbitrary states.
    #[derive(Debug, Clone)]
    enum Ev {
        Cw(u16),
        Fault,
        Stopped,
        Init,
        FaultPresent(bool),
    }

    fn any_event() -> impl Strategy<Value = Ev> {
        prop_oneof![
            prop::sample::select(vec![0x0000u16, 0x0002, 0x0006, 0x0007, 0x000F, 0x0080])
                .prop_map(Ev::Cw),
            any::<u16>().prop_map(Ev::Cw),
            Just(Ev::Fault),
            Just(Ev::Stopped),
            Just(Ev::Init),
            any::<bool>().prop_map(Ev::FaultPresent),
        ]
    }

    /// Runs the sequencer against `d`; the simulated plant finishes self-test, stops and
    /// clears fault conditions after a few cycles. Returns the number of steps taken.
    fn run(d: &mut Drive, limit: usize) -> Option<usize> {
        let mut s = Sequencer::new(u64::MAX);
        for i in 0..limit {
            let (w, p) = s.step(d.statusword(), at(i as u64 * 2000));
            if p == Progress::Reached {
                return Some(i);
            }
            d.on_controlword(w);
            if i == 2 {
                d.init_complete();
                d.stop_complete();
                d.set_fault_present(false);
            }
        }
        None
    }

    #[test]
    fn reaches_operation_enabled_from_each_state() {
        use DriveState as S;
        let setups: &[(S, &[u16], bool)] = &[
            (S::NotReadyToSwitchOn, &[], false),
            (S::SwitchOnDisabled, &[], false),
            (S::ReadyToSwitchOn, &[0x0006], false),
            (S::SwitchedOn, &[0x0006, 0x0007], false),
            (S::OperationEnabled, &[0x0006, 0x0007, 0x000F], false),
            (S::QuickStopActive, &[0x0006, 0x0007, 0x000F, 0x0002], false),
            (S::FaultReactionActive, &[0x0006, 0x0007, 0x000F], true),
            (S::Fault, &[0x0080], true),
        ];
        for &(target, cws, fault) in setups {
            let mut d = Drive::new(
                QuickStopOption::from_i16(6).unwrap(),
                FaultReaction::from_i16(2).unwrap(),
            );
            if target != S::NotReadyToSwitchOn {
                d.init_complete();
            }
            for &w in cws {
                d.on_controlword(w);
            }
            if fault {
                d.raise_fault();
                if target == S::Fault {
                    d.stop_complete();
                }
            }
            assert_eq!(d.state(), target);
            assert!(run(&mut d, 12).is_some(), "from {target:?}");
        }
    }

    proptest! {
        #[test]
        fn reaches_operation_enabled_from_any_history(
            qs in 0i16..=8,
            fr in 0i16..=4,
            history in proptest::collection::vec(any_event(), 0..40),
        ) {
            let mut d = Drive::new(
                QuickStopOption::from_i16(qs).unwrap(),
                FaultReaction::from_i16(fr).unwrap(),
            );
            for ev in history {
                match ev {
                    Ev::Cw(w) => { d.on_controlword(w); }
                    Ev::Fault => d.raise_fault(),
                    Ev::Stopped => d.stop_complete(),
                    Ev::Init => d.init_complete(),
                    Ev::FaultPresent(p) => d.set_fault_present(p),
                }
            }
            let steps = run(&mut d, 16);
            prop_assert!(steps.is_some(), "stuck in {:?}", d.state());
            prop_assert!(steps.unwrap() <= 10);
        }
    }
}
