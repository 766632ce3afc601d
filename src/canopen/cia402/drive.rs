//! The drive side of the CiA 402 state machine, as the emulator runs it.
//!
//! Pure: it is fed controlwords and application events (self-test done, fault, motion
//! stopped) and reports the statusword and what the power stage must do ([`DriveOutputs`]).
//! Ramps themselves are the plant's business; the machine only says which one applies and
//! waits for [`Drive::stop_complete`].

use super::word::{statusword as sw, Command, DriveState, ModeOfOperation};

/// How the drive stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StopRamp {
    /// Drive function disabled at once: torque zero, brake engaged, motor coasts.
    Coast,
    /// Slow-down ramp (0x6084 / torque slope in CST).
    SlowDown,
    /// Quick-stop ramp (0x6085).
    QuickStop,
    /// At the current limit.
    CurrentLimit,
    /// At the voltage limit.
    VoltageLimit,
}

/// Quick stop option code (0x605A).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum QuickStopOption {
    /// 0: disable drive function.
    Disable,
    /// 1..=4: stop with the ramp, then Switch on disabled.
    ThenDisable(StopRamp),
    /// 5..=8: stop with the ramp and stay in Quick stop active.
    ThenStay(StopRamp),
}

impl QuickStopOption {
    /// From 0x605A; other values are manufacturer specific or reserved.
    pub fn from_i16(v: i16) -> Option<Self> {
        let ramp = |k| match k {
            1 => StopRamp::SlowDown,
            2 => StopRamp::QuickStop,
            3 => StopRamp::CurrentLimit,
            _ => StopRamp::VoltageLimit,
        };
        match v {
            0 => Some(Self::Disable),
            1..=4 => Some(Self::ThenDisable(ramp(v))),
            5..=8 => Some(Self::ThenStay(ramp(v - 4))),
            _ => None,
        }
    }

    fn ramp(self) -> StopRamp {
        match self {
            Self::Disable => StopRamp::Coast,
            Self::ThenDisable(r) | Self::ThenStay(r) => r,
        }
    }
}

/// Fault reaction option code (0x605E).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FaultReaction(pub StopRamp);

impl FaultReaction {
    /// From 0x605E (0 = disable drive function, 1..=4 ramps).
    pub fn from_i16(v: i16) -> Option<Self> {
        Some(Self(match v {
            0 => StopRamp::Coast,
            1 => StopRamp::SlowDown,
            2 => StopRamp::QuickStop,
            3 => StopRamp::CurrentLimit,
            4 => StopRamp::VoltageLimit,
            _ => return None,
        }))
    }
}

/// What the power stage must do in the current state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveOutputs {
    /// High voltage applied to the power stage (statusword bit 4).
    pub voltage_enabled: bool,
    /// The motor may produce torque; `false` means torque must be zero.
    pub torque_enabled: bool,
    /// The drive follows its target (0x6071 in CST).
    pub follow_target: bool,
    /// The holding brake must be engaged.
    pub brake_engaged: bool,
    /// A stop in progress and its ramp.
    pub stopping: Option<StopRamp>,
}

/// Statusword bits the application owns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveFlags {
    /// Bit 7.
    pub warning: bool,
    /// Bit 9.
    pub remote: bool,
    /// Bit 10.
    pub target_reached: bool,
    /// Bit 11.
    pub internal_limit: bool,
    /// Bit 13 in CSP and PP.
    pub following_error: bool,
    /// Bit 12 in modes that are not cyclic synchronous (set-point acknowledge, homing attained…).
    pub mode_specific_12: bool,
}

/// The drive-side state machine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Drive {
    state: DriveState,
    mode: ModeOfOperation,
    quick_stop: QuickStopOption,
    fault_reaction: FaultReaction,
    prev_cw: u16,
    fault_present: bool,
    stopped: bool,
    /// Application-owned statusword bits.
    pub flags: DriveFlags,
}

impl Drive {
    /// A drive just powered on (Not ready to switch on), in CST.
    pub fn new(quick_stop: QuickStopOption, fault_reaction: FaultReaction) -> Self {
        Self {
            state: DriveState::NotReadyToSwitchOn,
            mode: ModeOfOperation::CyclicSyncTorque,
            quick_stop,
            fault_reaction,
            prev_cw: 0,
            fault_present: false,
            stopped: false,
            flags: DriveFlags {
                remote: true,
                ..DriveFlags::default()
            },
        }
    }

    /// Current state.
    pub fn state(&self) -> DriveState {
        self.state
    }

    /// Mode of operation (display value).
    pub fn mode(&self) -> ModeOfOperation {
        self.mode
    }

    /// Applies 0x6060.
    pub fn set_mode(&mut self, mode: ModeOfOperation) {
        self.mode = mode;
    }

    /// Transition 1: self-test finished.
    pub fn init_complete(&mut self) {
        if self.state == DriveState::NotReadyToSwitchOn {
            self.state = DriveState::SwitchOnDisabled;
        }
    }

    /// While a fault condition persists, fault reset is refused.
    pub fn set_fault_present(&mut self, present: bool) {
        self.fault_present = present;
    }

    /// Transition 13: a fault was detected (any state except the fault states themselves).
    pub fn raise_fault(&mut self) {
        if matches!(
            self.state,
            DriveState::FaultReactionActive | DriveState::Fault
        ) {
            return;
        }
        self.state = DriveState::FaultReactionActive;
        self.stopped = false;
        if self.fault_reaction.0 == StopRamp::Coast {
            self.state = DriveState::Fault;
        }
    }

    /// The plant reports standstill: ends a quick stop (transition 12, or stay for options
    /// 5..=8) or the fault reaction (transition 14).
    pub fn stop_complete(&mut self) {
        match self.state {
            DriveState::QuickStopActive => match self.quick_stop {
                QuickStopOption::ThenStay(_) => self.stopped = true,
                _ => self.state = DriveState::SwitchOnDisabled,
            },
            DriveState::FaultReactionActive => self.state = DriveState::Fault,
            _ => {}
        }
    }

    /// Processes a received controlword; returns (from, to) if the state changed.
    pub fn on_controlword(&mut self, cw: u16) -> Option<(DriveState, DriveState)> {
        use DriveState as S;
        let rising_reset = cw & super::controlword::FAULT_RESET != 0
            && self.prev_cw & super::controlword::FAULT_RESET == 0;
        self.prev_cw = cw;
        let from = self.state;
        let to = match (from, Command::from_controlword(cw)) {
            (S::SwitchOnDisabled, Command::Shutdown) => S::ReadyToSwitchOn,
            (S::ReadyToSwitchOn, Command::SwitchOn) => S::SwitchedOn,
            // "Switch on + enable operation": transitions 3 and 4 in one go.
            (S::ReadyToSwitchOn, Command::EnableOperation) => S::OperationEnabled,
            (S::ReadyToSwitchOn, Command::QuickStop | Command::DisableVoltage) => {
                S::SwitchOnDisabled
            }
            (S::SwitchedOn, Command::EnableOperation) => S::OperationEnabled,
            (S::SwitchedOn, Command::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchedOn, Command::QuickStop | Command::DisableVoltage) => S::SwitchOnDisabled,
            (S::OperationEnabled, Command::SwitchOn) => S::SwitchedOn,
            (S::OperationEnabled, Command::Shutdown) => S::ReadyToSwitchOn,
            (S::OperationEnabled, Command::DisableVoltage) => S::SwitchOnDisabled,
            (S::OperationEnabled, Command::QuickStop) => {
                if self.quick_stop == QuickStopOption::Disable {
                    S::SwitchOnDisabled
                } else {
                    self.stopped = false;
                    S::QuickStopActive
                }
            }
            (S::QuickStopActive, Command::DisableVoltage) => S::SwitchOnDisabled,
            (S::QuickStopActive, Command::EnableOperation)
                if matches!(self.quick_stop, QuickStopOption::ThenStay(_)) =>
            {
                S::OperationEnabled
            }
            (S::Fault, Command::FaultReset) if rising_reset && !self.fault_present => {
                S::SwitchOnDisabled
            }
            (s, _) => s,
        };
        self.state = to;
        (from != to).then_some((from, to))
    }

    /// What the power stage must do now.
    pub fn outputs(&self) -> DriveOutputs {
        use DriveState as S;
        let off = DriveOutputs {
            voltage_enabled: false,
            torque_enabled: false,
            follow_target: false,
            brake_engaged: true,
            stopping: None,
        };
        let stop = |ramp: StopRamp| DriveOutputs {
            voltage_enabled: ramp != StopRamp::Coast,
            torque_enabled: ramp != StopRamp::Coast,
            follow_target: false,
            brake_engaged: ramp == StopRamp::Coast,
            stopping: Some(ramp),
        };
        match self.state {
            S::NotReadyToSwitchOn | S::SwitchOnDisabled | S::ReadyToSwitchOn | S::Fault => off,
            S::SwitchedOn => DriveOutputs {
                voltage_enabled: true,
                ..off
            },
            S::OperationEnabled => DriveOutputs {
                voltage_enabled: true,
                torque_enabled: true,
                follow_target: true,
                brake_engaged: false,
                stopping: None,
            },
            S::QuickStopActive if self.stopped => DriveOutputs {
                // Options 5..=8 after the stop: standstill held with the brake released.
                stopping: None,
                ..stop(self.quick_stop.ramp())
            },
            S::QuickStopActive => stop(self.quick_stop.ramp()),
            S::FaultReactionActive => stop(self.fault_reaction.0),
        }
    }

    /// The statusword (0x6041).
    pub fn statusword(&self) -> u16 {
        let out = self.outputs();
        let f = &self.flags;
        let bit = |c: bool, b: u16| if c { b } else { 0 };
        let mut w = self.state.statusword_bits()
            | bit(out.voltage_enabled, sw::VOLTAGE_ENABLED)
            | bit(f.warning, sw::WARNING)
            | bit(f.remote, sw::REMOTE)
            | bit(f.target_reached, sw::TARGET_REACHED)
            | bit(f.internal_limit, sw::INTERNAL_LIMIT_ACTIVE);
        if self.mode.is_cyclic_sync() {
            w |= bit(out.follow_target, sw::DRIVE_FOLLOWS_COMMAND);
        } else {
            w |= bit(f.mode_specific_12, sw::MODE_SPECIFIC_12);
        }
        if matches!(
            self.mode,
            ModeOfOperation::CyclicSyncPosition | ModeOfOperation::ProfilePosition
        ) {
            w |= bit(f.following_error, sw::FOLLOWING_ERROR);
        }
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use DriveState as S;

    fn drive(qs: i16, fr: i16) -> Drive {
        let mut d = Drive::new(
            QuickStopOption::from_i16(qs).unwrap(),
            FaultReaction::from_i16(fr).unwrap(),
        );
        d.flags.remote = false;
        d
    }

    #[test]
    fn power_up_to_operation_enabled_with_statuswords() {
        let mut d = drive(2, 2);
        assert_eq!(d.statusword(), 0x0020);
        assert_eq!(d.on_controlword(0x0006), None, "not ready ignores commands");
        d.init_complete();
        assert_eq!(d.statusword(), 0x0060);
        assert_eq!(
            d.on_controlword(0x0006),
            Some((S::SwitchOnDisabled, S::ReadyToSwitchOn))
        );
        assert_eq!(d.statusword(), 0x0021);
        assert_eq!(
            d.on_controlword(0x0007),
            Some((S::ReadyToSwitchOn, S::SwitchedOn))
        );
        assert_eq!(d.statusword(), 0x0033);
        assert!(d.outputs().brake_engaged && !d.outputs().torque_enabled);
        assert_eq!(
            d.on_controlword(0x000F),
            Some((S::SwitchedOn, S::OperationEnabled))
        );
        // CST: bit 12 = drive follows the command value.
        assert_eq!(d.statusword(), 0x1037);
        let o = d.outputs();
        assert!(o.torque_enabled && o.follow_target && !o.brake_engaged);
        d.flags.remote = true;
        d.flags.target_reached = true;
        assert_eq!(d.statusword(), 0x1637);
    }

    #[test]
    fn every_transition() {
        let up = |d: &mut Drive, target: S| {
            d.init_complete();
            for cw in [0x0006, 0x0007, 0x000F] {
                if d.state() == target {
                    break;
                }
                d.on_controlword(cw);
            }
            assert_eq!(d.state(), target);
        };
        let cases: &[(S, u16, S)] = &[
            (S::ReadyToSwitchOn, 0x0007, S::SwitchedOn),       // 3
            (S::ReadyToSwitchOn, 0x000F, S::OperationEnabled), // 3 + 4
            (S::ReadyToSwitchOn, 0x0002, S::SwitchOnDisabled), // 7 quick stop
            (S::ReadyToSwitchOn, 0x0000, S::SwitchOnDisabled), // 7 disable voltage
            (S::ReadyToSwitchOn, 0x0006, S::ReadyToSwitchOn),
            (S::SwitchedOn, 0x0006, S::ReadyToSwitchOn), // 6
            (S::SwitchedOn, 0x0000, S::SwitchOnDisabled), // 10
            (S::SwitchedOn, 0x0002, S::SwitchOnDisabled), // 10
            (S::OperationEnabled, 0x0007, S::SwitchedOn), // 5
            (S::OperationEnabled, 0x0006, S::ReadyToSwitchOn), // 8
            (S::OperationEnabled, 0x0000, S::SwitchOnDisabled), // 9
            (S::OperationEnabled, 0x0002, S::QuickStopActive), // 11
            (S::OperationEnabled, 0x0080, S::OperationEnabled), // bit 7: no command
            (S::SwitchOnDisabled, 0x0007, S::SwitchOnDisabled),
            (S::SwitchOnDisabled, 0x000F, S::SwitchOnDisabled),
        ];
        for &(from, cw, to) in cases {
            let mut d = drive(2, 2);
            up(&mut d, from);
            d.on_controlword(cw);
            assert_eq!(d.state(), to, "{from:?} + {cw:#06x}");
        }
    }

    #[test]
    fn quick_stop_reactions() {
        // Option 2: ramp, then Switch on disabled (12).
        let mut d = drive(2, 2);
        d.init_complete();
        for cw in [0x0006, 0x0007, 0x000F, 0x0002] {
            d.on_controlword(cw);
        }
        assert_eq!(d.state(), S::QuickStopActive);
        assert_eq!(d.statusword() & 0x006F, 0x0007);
        assert_eq!(d.outputs().stopping, Some(StopRamp::QuickStop));
        assert!(!d.outputs().follow_target);
        assert_eq!(
            d.on_controlword(0x000F),
            None,
            "16 not allowed for option 2"
        );
        d.stop_complete();
        assert_eq!(d.state(), S::SwitchOnDisabled);

        // Option 6: ramp, stay; enable operation returns (16); disable voltage leaves (12).
        let mut d = drive(6, 2);
        d.init_complete();
        for cw in [0x0006, 0x0007, 0x000F, 0x0002] {
            d.on_controlword(cw);
        }
        d.stop_complete();
        assert_eq!(d.state(), S::QuickStopActive);
        assert_eq!(d.outputs().stopping, None);
        assert_eq!(
            d.on_controlword(0x000F),
            Some((S::QuickStopActive, S::OperationEnabled))
        );
        d.on_controlword(0x0002);
        assert_eq!(
            d.on_controlword(0x0000),
            Some((S::QuickStopActive, S::SwitchOnDisabled))
        );

        // Option 0: drive function disabled at once.
        let mut d = drive(0, 0);
        d.init_complete();
        for cw in [0x0006, 0x0007, 0x000F, 0x0002] {
            d.on_controlword(cw);
        }
        assert_eq!(d.state(), S::SwitchOnDisabled);
        assert!(QuickStopOption::from_i16(9).is_none());
        assert!(FaultReaction::from_i16(5).is_none());
    }

    #[test]
    fn fault_reaction_and_reset_edge() {
        let mut d = drive(2, 1);
        d.init_complete();
        for cw in [0x0006, 0x0007, 0x000F] {
            d.on_controlword(cw);
        }
        d.raise_fault();
        assert_eq!(d.state(), S::FaultReactionActive);
        assert_eq!(d.statusword() & 0x004F, 0x000F);
        assert_eq!(d.outputs().stopping, Some(StopRamp::SlowDown));
        assert_eq!(
            d.on_controlword(0x0080),
            None,
            "no reset during the reaction"
        );
        d.stop_complete();
        assert_eq!(d.state(), S::Fault);
        assert_eq!(d.statusword() & 0x004F, 0x0008);
        let o = d.outputs();
        assert!(!o.torque_enabled && o.brake_engaged);
        // Bit 7 was already high: no edge.
        assert_eq!(d.on_controlword(0x0080), None);
        d.on_controlword(0x0000);
        d.set_fault_present(true);
        assert_eq!(d.on_controlword(0x0080), None, "fault still present");
        d.on_controlword(0x0000);
        d.set_fault_present(false);
        assert_eq!(
            d.on_controlword(0x0080),
            Some((S::Fault, S::SwitchOnDisabled))
        );

        // Reaction 0: straight to Fault, torque zero, brake engaged.
        let mut d = drive(2, 0);
        d.init_complete();
        d.raise_fault();
        assert_eq!(d.state(), S::Fault);
    }

    #[test]
    fn mode_specific_bits() {
        let mut d = drive(2, 2);
        d.set_mode(ModeOfOperation::CyclicSyncPosition);
        d.init_complete();
        for cw in [0x0006, 0x0007, 0x000F] {
            d.on_controlword(cw);
        }
        d.flags.following_error = true;
        assert_eq!(d.statusword(), 0x3037);
        d.set_mode(ModeOfOperation::CyclicSyncVelocity);
        assert_eq!(
            d.statusword(),
            0x1037,
            "bit 13 is not following error in CSV"
        );
        d.set_mode(ModeOfOperation::Homing);
        d.flags.mode_specific_12 = false;
        assert_eq!(d.statusword(), 0x0037);
    }
}
