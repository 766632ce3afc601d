//! CiA 402 (IEC 61800-7-201) drive profile: the power-drive state machine, controlword and
//! statusword encodings, modes of operation, the drive side (run by the emulator) and the
//! master-side sequencer that brings a drive to Operation enabled.
//!
//! Both sides share the encodings in [`word`] so that what the sequencer sends and what the
//! emulated drive understands cannot drift apart; the tests check both against the bit
//! patterns of the standard, written out by hand.

pub mod drive;
pub mod sequencer;
pub mod word;

pub use drive::{Drive, DriveFlags, DriveOutputs, FaultReaction, QuickStopOption, StopRamp};
pub use sequencer::{Progress, Sequencer};
pub use word::{controlword, Command, DriveState, ModeOfOperation};

/// Object indices of the CiA 402 objects urcan uses (see docs/architecture.md, "CANopen map").
pub mod objects {
    /// Controlword, UNSIGNED16.
    pub const CONTROLWORD: u16 = 0x6040;
    /// Statusword, UNSIGNED16.
    pub const STATUSWORD: u16 = 0x6041;
    /// Abort connection option code, INTEGER16: what the drive does when the master's
    /// heartbeat (or another monitored connection) is lost. 0 no action, 1 fault signal
    /// (fault reaction 0x605E), 2 disable voltage command, 3 quick stop command.
    pub const ABORT_CONNECTION_OPTION: u16 = 0x6007;
    /// Quick stop option code, INTEGER16.
    pub const QUICK_STOP_OPTION: u16 = 0x605A;
    /// Fault reaction option code, INTEGER16.
    pub const FAULT_REACTION_OPTION: u16 = 0x605E;
    /// Modes of operation, INTEGER8.
    pub const MODES_OF_OPERATION: u16 = 0x6060;
    /// Quick stop deceleration, UNSIGNED32, motor encoder counts/s².
    pub const QUICK_STOP_DECELERATION: u16 = 0x6085;
    /// Modes of operation display, INTEGER8.
    pub const MODES_OF_OPERATION_DISPLAY: u16 = 0x6061;
    /// Position actual value, INTEGER32.
    pub const POSITION_ACTUAL: u16 = 0x6064;
    /// Velocity actual value, INTEGER32.
    pub const VELOCITY_ACTUAL: u16 = 0x606C;
    /// Target torque, INTEGER16 (‰ of rated torque).
    pub const TARGET_TORQUE: u16 = 0x6071;
    /// Max torque, UNSIGNED16.
    pub const MAX_TORQUE: u16 = 0x6072;
    /// Rated current, UNSIGNED32 (mA).
    pub const RATED_CURRENT: u16 = 0x6075;
    /// Rated torque, UNSIGNED32 (mNm).
    pub const RATED_TORQUE: u16 = 0x6076;
    /// Torque actual value, INTEGER16.
    pub const TORQUE_ACTUAL: u16 = 0x6077;
    /// Current actual value, INTEGER16 (‰ of rated current).
    pub const CURRENT_ACTUAL: u16 = 0x6078;
    /// Additional position actual value, ARRAY of INTEGER32.
    pub const ADDITIONAL_POSITION: u16 = 0x60E4;
    /// Supported drive modes, UNSIGNED32.
    pub const SUPPORTED_MODES: u16 = 0x6502;
    /// Following error window, UNSIGNED32, motor counts (CSP/PP: |target − actual| beyond it
    /// for 0x6066 is a following error).
    pub const FOLLOWING_ERROR_WINDOW: u16 = 0x6065;
    /// Following error time out, UNSIGNED16, ms.
    pub const FOLLOWING_ERROR_TIMEOUT: u16 = 0x6066;
    /// Software position limit, ARRAY of INTEGER32: 1 min, 2 max position, motor counts.
    pub const SOFTWARE_POSITION_LIMIT: u16 = 0x607D;
    /// Max profile velocity, UNSIGNED32, motor counts/s.
    pub const MAX_PROFILE_VELOCITY: u16 = 0x607F;
    /// Max motor speed, UNSIGNED32, rpm.
    pub const MAX_MOTOR_SPEED: u16 = 0x6080;
}
