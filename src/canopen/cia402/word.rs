//! Controlword / statusword encodings and modes of operation (CiA 402-2 §8.4).

/// The eight states of the power-drive state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DriveState {
    /// Low-level power on, self-test running; the drive does not accept commands.
    NotReadyToSwitchOn,
    /// Initialised; high voltage may not be switched on.
    SwitchOnDisabled,
    /// High voltage may be applied; drive function disabled.
    ReadyToSwitchOn,
    /// High voltage applied, power amplifier ready; drive function disabled.
    SwitchedOn,
    /// Drive function enabled: the drive follows its target.
    OperationEnabled,
    /// Quick-stop function being executed (or, for options 5..8, standing still after it).
    QuickStopActive,
    /// A fault occurred; the fault reaction is being executed.
    FaultReactionActive,
    /// Fault reaction complete; drive function disabled.
    Fault,
}

/// (mask, value) of the statusword for each state (CiA 402-2 table 30).
const STATE_PATTERNS: [(DriveState, u16, u16); 8] = [
    (DriveState::NotReadyToSwitchOn, 0x004F, 0x0000),
    (DriveState::SwitchOnDisabled, 0x004F, 0x0040),
    (DriveState::ReadyToSwitchOn, 0x006F, 0x0021),
    (DriveState::SwitchedOn, 0x006F, 0x0023),
    (DriveState::OperationEnabled, 0x006F, 0x0027),
    (DriveState::QuickStopActive, 0x006F, 0x0007),
    (DriveState::FaultReactionActive, 0x004F, 0x000F),
    (DriveState::Fault, 0x004F, 0x0008),
];

impl DriveState {
    /// Decodes the state from a statusword; `None` for bit patterns the standard does not
    /// define (a device bug or a corrupted frame, never a panic).
    pub fn from_statusword(sw: u16) -> Option<Self> {
        STATE_PATTERNS
            .iter()
            .find(|(_, m, v)| sw & m == *v)
            .map(|(s, _, _)| *s)
    }

    /// The state bits (0, 1, 2, 3, 5, 6) of the statusword for this state. Bit 5 (quick stop,
    /// active low) is set in every state except Quick stop active.
    pub fn statusword_bits(self) -> u16 {
        let v = STATE_PATTERNS
            .iter()
            .find(|(s, _, _)| *s == self)
            .map_or(0, |(_, _, v)| *v);
        if self == DriveState::QuickStopActive {
            v
        } else {
            v | statusword::QUICK_STOP
        }
    }
}

/// Statusword bits.
pub mod statusword {
    /// Bit 0.
    pub const READY_TO_SWITCH_ON: u16 = 1 << 0;
    /// Bit 1.
    pub const SWITCHED_ON: u16 = 1 << 1;
    /// Bit 2.
    pub const OPERATION_ENABLED: u16 = 1 << 2;
    /// Bit 3.
    pub const FAULT: u16 = 1 << 3;
    /// Bit 4: high voltage applied.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Bit 5: quick stop, active low (0 = quick stop in progress).
    pub const QUICK_STOP: u16 = 1 << 5;
    /// Bit 6.
    pub const SWITCH_ON_DISABLED: u16 = 1 << 6;
    /// Bit 7.
    pub const WARNING: u16 = 1 << 7;
    /// Bit 9: controlword is processed (remote).
    pub const REMOTE: u16 = 1 << 9;
    /// Bit 10.
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// Bit 11.
    pub const INTERNAL_LIMIT_ACTIVE: u16 = 1 << 11;
    /// Bit 12: mode specific. In CSP/CSV/CST: set = the drive follows the command value
    /// ("target value ignored" inverted).
    pub const MODE_SPECIFIC_12: u16 = 1 << 12;
    /// Bit 13: mode specific. In CSP (and PP): following error.
    pub const MODE_SPECIFIC_13: u16 = 1 << 13;
    /// Alias of bit 12 for the cyclic synchronous modes.
    pub const DRIVE_FOLLOWS_COMMAND: u16 = MODE_SPECIFIC_12;
    /// Alias of bit 13 for CSP.
    pub const FOLLOWING_ERROR: u16 = MODE_SPECIFIC_13;
}

/// Controlword bits and the command values a master sends.
pub mod controlword {
    /// Bit 0.
    pub const SWITCH_ON: u16 = 1 << 0;
    /// Bit 1.
    pub const ENABLE_VOLTAGE: u16 = 1 << 1;
    /// Bit 2: quick stop, active low.
    pub const QUICK_STOP: u16 = 1 << 2;
    /// Bit 3.
    pub const ENABLE_OPERATION: u16 = 1 << 3;
    /// Bit 7: fault reset on the rising edge.
    pub const FAULT_RESET: u16 = 1 << 7;
    /// Bit 8.
    pub const HALT: u16 = 1 << 8;

    /// Shutdown (transitions 2, 6, 8).
    pub const CMD_SHUTDOWN: u16 = 0x0006;
    /// Switch on (3) / disable operation (5).
    pub const CMD_SWITCH_ON: u16 = 0x0007;
    /// Disable operation (5): the same bits as switch on.
    pub const CMD_DISABLE_OPERATION: u16 = 0x0007;
    /// Enable operation (4, 16); also "switch on + enable operation" from Ready to switch on.
    pub const CMD_ENABLE_OPERATION: u16 = 0x000F;
    /// Quick stop (7, 10, 11).
    pub const CMD_QUICK_STOP: u16 = 0x0002;
    /// Disable voltage (7, 9, 10, 12).
    pub const CMD_DISABLE_VOLTAGE: u16 = 0x0000;
    /// Fault reset (15), effective on the 0 → 1 edge of bit 7.
    pub const CMD_FAULT_RESET: u16 = 0x0080;
}

/// A device-control command decoded from bits 0..3 and 7 of the controlword.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// `0xxx x110`.
    Shutdown,
    /// `0xxx 0111` (also "disable operation").
    SwitchOn,
    /// `0xxx 1111`.
    EnableOperation,
    /// `0xxx xx0x`.
    DisableVoltage,
    /// `0xxx x01x`.
    QuickStop,
    /// Bit 7 set: fault reset if it is a rising edge, otherwise no command.
    FaultReset,
}

impl Command {
    /// Decodes a controlword (CiA 402-2 table 28). Every u16 decodes to some command, so
    /// this cannot fail on bus input.
    pub fn from_controlword(cw: u16) -> Self {
        if cw & controlword::FAULT_RESET != 0 {
            return Command::FaultReset;
        }
        if cw & controlword::ENABLE_VOLTAGE == 0 {
            return Command::DisableVoltage;
        }
        if cw & controlword::QUICK_STOP == 0 {
            return Command::QuickStop;
        }
        if cw & controlword::SWITCH_ON == 0 {
            return Command::Shutdown;
        }
        if cw & controlword::ENABLE_OPERATION == 0 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        }
    }
}

/// Modes of operation (0x6060 / 0x6061 values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ModeOfOperation {
    /// 1: profile position.
    ProfilePosition,
    /// 3: profile velocity.
    ProfileVelocity,
    /// 4: profile torque.
    ProfileTorque,
    /// 6: homing.
    Homing,
    /// 7: interpolated position.
    InterpolatedPosition,
    /// 8: cyclic synchronous position.
    CyclicSyncPosition,
    /// 9: cyclic synchronous velocity.
    CyclicSyncVelocity,
    /// 10: cyclic synchronous torque.
    CyclicSyncTorque,
    /// Any other value (0 = no mode, negative = manufacturer specific).
    Other(i8),
}

impl ModeOfOperation {
    /// Profile position (PP), 1.
    pub const PP: i8 = 1;
    /// Profile velocity (PV), 3.
    pub const PV: i8 = 3;
    /// Profile torque (TQ), 4.
    pub const TQ: i8 = 4;
    /// Homing (HM), 6.
    pub const HM: i8 = 6;
    /// Interpolated position (IP), 7.
    pub const IP: i8 = 7;
    /// Cyclic synchronous position (CSP), 8: a position target each SYNC (`pd-drive`,
    /// `sp-drive`).
    pub const CSP: i8 = 8;
    /// Cyclic synchronous velocity (CSV), 9.
    pub const CSV: i8 = 9;
    /// Cyclic synchronous torque (CST), 10: a torque command each SYNC (`pd`, `pd-motor`,
    /// `sp`, `sp-central`).
    pub const CST: i8 = 10;

    /// From the 0x6060/0x6061 value.
    pub fn from_i8(v: i8) -> Self {
        match v {
            Self::PP => Self::ProfilePosition,
            Self::PV => Self::ProfileVelocity,
            Self::TQ => Self::ProfileTorque,
            Self::HM => Self::Homing,
            Self::IP => Self::InterpolatedPosition,
            Self::CSP => Self::CyclicSyncPosition,
            Self::CSV => Self::CyclicSyncVelocity,
            Self::CST => Self::CyclicSyncTorque,
            o => Self::Other(o),
        }
    }

    /// The 0x6060/0x6061 value.
    pub fn as_i8(self) -> i8 {
        match self {
            Self::ProfilePosition => Self::PP,
            Self::ProfileVelocity => Self::PV,
            Self::ProfileTorque => Self::TQ,
            Self::Homing => Self::HM,
            Self::InterpolatedPosition => Self::IP,
            Self::CyclicSyncPosition => Self::CSP,
            Self::CyclicSyncVelocity => Self::CSV,
            Self::CyclicSyncTorque => Self::CST,
            Self::Other(o) => o,
        }
    }

    /// CSP, CSV or CST: the master streams targets every SYNC.
    pub fn is_cyclic_sync(self) -> bool {
        matches!(
            self,
            Self::CyclicSyncPosition | Self::CyclicSyncVelocity | Self::CyclicSyncTorque
        )
    }

    /// Bit of this mode in 0x6502 supported drive modes (bit = mode − 1 for modes 1..=10).
    pub fn supported_bit(self) -> Option<u32> {
        match self.as_i8() {
            m @ 1..=10 => Some(1 << (m - 1)),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn statusword_patterns_by_hand() {
        use DriveState::*;
        let cases = [
            (0x0000, NotReadyToSwitchOn),
            (0x0040, SwitchOnDisabled),
            (0x0250, SwitchOnDisabled),
            (0x0021, ReadyToSwitchOn),
            (0x0231, ReadyToSwitchOn),
            (0x0023, SwitchedOn),
            (0x0233, SwitchedOn),
            (0x0027, OperationEnabled),
            (0x1637, OperationEnabled),
            (0x0007, QuickStopActive),
            (0x0217, QuickStopActive),
            (0x000F, FaultReactionActive),
            (0x0008, Fault),
            (0x0218, Fault),
        ];
        for (sw, st) in cases {
            assert_eq!(DriveState::from_statusword(sw), Some(st), "sw {sw:#06x}");
        }
        // Undefined patterns.
        assert_eq!(DriveState::from_statusword(0x0001), None);
        assert_eq!(DriveState::from_statusword(0x0061), None);

        assert_eq!(SwitchOnDisabled.statusword_bits(), 0x0060);
        assert_eq!(ReadyToSwitchOn.statusword_bits(), 0x0021);
        assert_eq!(OperationEnabled.statusword_bits(), 0x0027);
        assert_eq!(QuickStopActive.statusword_bits(), 0x0007);
        assert_eq!(Fault.statusword_bits(), 0x0028);
    }

    #[test]
    fn controlword_commands_by_hand() {
        assert_eq!(Command::from_controlword(0x0006), Command::Shutdown);
        assert_eq!(Command::from_controlword(0x000E), Command::Shutdown);
        assert_eq!(Command::from_controlword(0x0007), Command::SwitchOn);
        assert_eq!(Command::from_controlword(0x000F), Command::EnableOperation);
        assert_eq!(Command::from_controlword(0x001F), Command::EnableOperation);
        assert_eq!(Command::from_controlword(0x0002), Command::QuickStop);
        assert_eq!(Command::from_controlword(0x000B), Command::QuickStop);
        assert_eq!(Command::from_controlword(0x0000), Command::DisableVoltage);
        assert_eq!(Command::from_controlword(0x000D), Command::DisableVoltage);
        assert_eq!(Command::from_controlword(0x0080), Command::FaultReset);
        assert_eq!(controlword::CMD_SHUTDOWN, 0x0006);
        assert_eq!(controlword::CMD_SWITCH_ON, 0x0007);
        assert_eq!(controlword::CMD_ENABLE_OPERATION, 0x000F);
        assert_eq!(controlword::CMD_QUICK_STOP, 0x0002);
        assert_eq!(controlword::CMD_DISABLE_VOLTAGE, 0x0000);
        assert_eq!(controlword::CMD_FAULT_RESET, 0x0080);
    }

    #[test]
    fn modes() {
        assert_eq!(
            ModeOfOperation::from_i8(10),
            ModeOfOperation::CyclicSyncTorque
        );
        assert_eq!(
            ModeOfOperation::from_i8(8),
            ModeOfOperation::CyclicSyncPosition
        );
        assert_eq!(
            ModeOfOperation::from_i8(9),
            ModeOfOperation::CyclicSyncVelocity
        );
        assert_eq!(ModeOfOperation::from_i8(-1), ModeOfOperation::Other(-1));
        assert!(ModeOfOperation::CyclicSyncTorque.is_cyclic_sync());
        assert!(!ModeOfOperation::Homing.is_cyclic_sync());
        assert_eq!(
            ModeOfOperation::CyclicSyncTorque.supported_bit(),
            Some(0x200)
        );
    }

    proptest! {
        #[test]
        fn mode_roundtrip(v: i8) {
            prop_assert_eq!(ModeOfOperation::from_i8(v).as_i8(), v);
        }

        #[test]
        fn state_bits_decode_to_state(sw: u16) {
            if let Some(s) = DriveState::from_statusword(sw) {
                prop_assert_eq!(DriveState::from_statusword(s.statusword_bits()), Some(s));
            }
        }
    }
}
