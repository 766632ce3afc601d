//! The LSS master: one service at a time, fed frames and time, returning frames to send and,
//! once the service is over, its outcome.
//!
//! Every slave answers on the one COB-ID 0x7E4, so an answer cannot say which slave sent it.
//! Where CiA 305 expects one slave to answer (configuration, inquiry, the end of a fastscan) the
//! master waits a short settle time after the first answer and counts the answers in it: two
//! slaves in configuration at once, or two devices with one identity, would otherwise be taken
//! for one. On a real bus two identical frames sent at the same instant merge into one, so the
//! count is a lower bound there; `urcan commission` checks the result with an SDO scan too.
//!
//! Fastscan (CiA 305 §8.4.2) finds the lowest LSS address among the non-configured slaves in
//! at most 1 + 4 × 33 steps: one "is anybody there" (BitChecked 0x80), then for each of the four
//! parts 32 one-bit questions ("does any slave have these bits, with this bit 0?": silence means
//! the bit is 1) and one confirmation that moves the slaves on to the next part. The slave that
//! confirms the fourth part is in configuration, alone.

use super::{
    bit_timing_index, error_meaning, Address, ErrorCode, LssFrameError, Mode, Part, RemoteField,
    Request, Response, Service, FASTSCAN_CONFIRM, SLAVE_TO_MASTER, UNCONFIGURED,
};
use crate::canopen::{CanFrame, Micros, Monotonic};

/// The master's timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MasterConfig {
    /// How long a service that needs an answer waits for it, µs.
    pub timeout: Micros,
    /// How long one fastscan step waits before it takes silence for "no slave matches", µs:
    /// the time the slowest slave takes to answer, which on a real bus is well under 10 ms.
    pub scan_timeout: Micros,
    /// After the first answer, how long further answers are counted, µs.
    pub settle: Micros,
}

impl Default for MasterConfig {
    fn default() -> Self {
        Self {
            timeout: 1_000_000,
            scan_timeout: 100_000,
            settle: 10_000,
        }
    }
}

/// A service the master can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Every slave to `Mode` (no answer).
    SwitchGlobal(Mode),
    /// The slave with this address to configuration (the others to waiting).
    SwitchSelective(Address),
    /// Node-ID for the slave in configuration (1..=127, or 0xFF).
    ConfigureNodeId(u8),
    /// Bit rate (bit/s, of CiA 305's standard table) for the slave in configuration.
    ConfigureBitRate(u32),
    /// Every slave in configuration switches to its configured bit rate after `delay_ms` (no
    /// answer).
    ActivateBitTiming {
        /// The switch delay, ms.
        delay_ms: u16,
    },
    /// The slave in configuration stores node-ID and bit timing.
    Store,
    /// One part of the address of the slave in configuration.
    InquireIdentity(Part),
    /// The active node-ID of the slave in configuration.
    InquireNodeId,
    /// Is any slave in this range (vendor and product exact, revision and serial inclusive)?
    IdentifyRemote {
        /// The low end (its vendor and product are the ones matched).
        low: Address,
        /// The high end of revision and serial.
        high: Address,
    },
    /// Is any slave without an active and a pending node-ID?
    IdentifyNonConfigured,
    /// Find the lowest address among the non-configured slaves; it ends in configuration.
    Fastscan,
}

impl Command {
    fn service(&self) -> Service {
        match self {
            Command::SwitchGlobal(_) => Service::SwitchGlobal,
            Command::SwitchSelective(_) => Service::SwitchSelective,
            Command::ConfigureNodeId(_) => Service::ConfigureNodeId,
            Command::ConfigureBitRate(_) => Service::ConfigureBitTiming,
            Command::ActivateBitTiming { .. } => Service::ActivateBitTiming,
            Command::Store => Service::Store,
            Command::InquireIdentity(_) => Service::InquireIdentity,
            Command::InquireNodeId => Service::InquireNodeId,
            Command::IdentifyRemote { .. } => Service::IdentifyRemote,
            Command::IdentifyNonConfigured => Service::IdentifyNonConfigured,
            Command::Fastscan => Service::Fastscan,
        }
    }
}

/// What a finished service returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Done (switches, activation, a configuration the slave confirmed).
    Done,
    /// An inquired part of the address.
    Identity(u32),
    /// The inquired node-ID (0xFF: none).
    NodeId(u8),
    /// Identify services: whether any slave answered.
    Present(bool),
    /// Fastscan: the address found (its slave is in configuration), or `None`: no
    /// non-configured slave answered at all.
    Found(Option<Address>),
}

/// Why a service failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LssError {
    /// A service was started while another runs.
    #[error("LSS {running} is still running; {requested} must wait for it")]
    Busy {
        /// The service running.
        running: Service,
        /// The one refused.
        requested: Service,
    },
    /// Not a node-ID LSS can give.
    #[error(
        "node-ID {0} cannot be configured: CiA 305 node-IDs are 1..=127, or 0xFF to unconfigure"
    )]
    InvalidNodeId(u8),
    /// Not a bit rate of CiA 305's standard table.
    #[error("{0} bit/s is not in CiA 305's bit timing table (1000, 800, 500, 250, 125, 50, 20, 10 kbit/s)")]
    UnsupportedBitRate(u32),
    /// No answer in time.
    #[error("LSS {service}: no answer within {ms} ms{hint}", ms = after / 1000)]
    Timeout {
        /// The service.
        service: Service,
        /// The time waited, µs.
        after: Micros,
        /// What silence means here.
        hint: &'static str,
    },
    /// The slave answered with an error code.
    #[error("LSS {service} refused: error code {code} ({meaning})", code = code.code)]
    Refused {
        /// The service.
        service: Service,
        /// The slave's error code.
        code: ErrorCode,
        /// What CiA 305 says it means.
        meaning: String,
    },
    /// More than one slave answered where one must.
    #[error("LSS {service}: {count} slaves answered where one must{hint}")]
    SeveralAnswered {
        /// The service.
        service: Service,
        /// Answers counted in the settle time.
        count: usize,
        /// What that means here.
        hint: &'static str,
    },
    /// Fastscan: the slave being scanned stopped answering part way.
    #[error("LSS fastscan: no slave confirmed the {part} 0x{value:08X} found so far (a slave left the bus or was configured during the scan, or answered a question after the settle time and was taken for an answer to the next)")]
    FastscanLost {
        /// The part being confirmed.
        part: Part,
        /// Its value as scanned.
        value: u32,
    },
}

/// What is being waited for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Expect {
    SwitchSelective,
    ConfigureNodeId,
    ConfigureBitTiming,
    Store,
    Identity(Part),
    NodeId,
    IdentifySlave,
    IdentifyNonConfigured,
}

impl Expect {
    fn matches(self, r: &Response) -> bool {
        matches!(
            (self, r),
            (Expect::SwitchSelective, Response::SwitchSelective)
                | (Expect::ConfigureNodeId, Response::ConfigureNodeId(_))
                | (Expect::ConfigureBitTiming, Response::ConfigureBitTiming(_))
                | (Expect::Store, Response::Store(_))
                | (Expect::NodeId, Response::NodeId(_))
                | (Expect::IdentifySlave, Response::IdentifySlave)
                | (
                    Expect::IdentifyNonConfigured,
                    Response::IdentifyNonConfiguredSlave
                )
        ) || matches!((self, r), (Expect::Identity(p), Response::Identity(q, _)) if p == *q)
    }
}

/// Where a fastscan stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ScanStep {
    /// The reset question (BitChecked 0x80).
    Reset,
    /// Asking about bit `bit` of part `sub`.
    Bit { sub: u8, bit: u8 },
    /// Confirming part `sub` and moving on.
    Confirm { sub: u8 },
}

#[derive(Debug, Clone, Copy)]
struct Running {
    command: Command,
    expect: Option<Expect>,
    /// When the wait ends: the timeout, or the end of the settle time once answered.
    deadline: Monotonic,
    /// The timeout this wait started with, µs (for the message).
    waited: Micros,
    answers: usize,
    /// The first answer.
    first: Option<Response>,
    scan: Option<(ScanStep, [u32; 4])>,
}

/// The LSS master.
#[derive(Debug, Clone)]
pub struct LssMaster {
    cfg: MasterConfig,
    running: Option<Running>,
    /// Frames on 0x7E4 that no service was waiting for, or that did not decode.
    stray: u64,
    /// Fastscan steps sent by the last fastscan (its cost, for reports and tests).
    scan_steps: u32,
}

impl Default for LssMaster {
    fn default() -> Self {
        Self::new(MasterConfig::default())
    }
}

impl LssMaster {
    /// An idle master.
    pub fn new(cfg: MasterConfig) -> Self {
        Self {
            cfg,
            running: None,
            stray: 0,
            scan_steps: 0,
        }
    }

    /// True while a service runs.
    pub fn busy(&self) -> bool {
        self.running.is_some()
    }

    /// LSS frames received that no service expected (late answers, other masters, garbage).
    pub fn stray(&self) -> u64 {
        self.stray
    }

    /// The fastscan questions the last (or running) fastscan sent.
    pub fn scan_steps(&self) -> u32 {
        self.scan_steps
    }

    /// Starts `command`. Services without an answer (switch global, activate) are over at
    /// once: their outcome is returned here. Otherwise `Ok(None)` and the outcome comes from
    /// [`LssMaster::handle`] or [`LssMaster::poll`].
    pub fn start(
        &mut self,
        command: Command,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) -> Result<Option<Outcome>, LssError> {
        if let Some(r) = &self.running {
            return Err(LssError::Busy {
                running: r.command.service(),
                requested: command.service(),
            });
        }
        let (requests, expect): (Vec<Request>, Option<Expect>) = match command {
            Command::SwitchGlobal(m) => (vec![Request::SwitchGlobal(m)], None),
            Command::SwitchSelective(a) => (
                Part::ALL
                    .iter()
                    .map(|p| Request::SwitchSelective(*p, a.parts()[p.index()]))
                    .collect(),
                Some(Expect::SwitchSelective),
            ),
            Command::ConfigureNodeId(n) => {
                if !(1..=127).contains(&n) && n != UNCONFIGURED {
                    return Err(LssError::InvalidNodeId(n));
                }
                (
                    vec![Request::ConfigureNodeId(n)],
                    Some(Expect::ConfigureNodeId),
                )
            }
            Command::ConfigureBitRate(r) => {
                let index = bit_timing_index(r).ok_or(LssError::UnsupportedBitRate(r))?;
                (
                    vec![Request::ConfigureBitTiming { table: 0, index }],
                    Some(Expect::ConfigureBitTiming),
                )
            }
            Command::ActivateBitTiming { delay_ms } => {
                (vec![Request::ActivateBitTiming { delay_ms }], None)
            }
            Command::Store => (vec![Request::Store], Some(Expect::Store)),
            Command::InquireIdentity(p) => {
                (vec![Request::InquireIdentity(p)], Some(Expect::Identity(p)))
            }
            Command::InquireNodeId => (vec![Request::InquireNodeId], Some(Expect::NodeId)),
            Command::IdentifyRemote { low, high } => (
                RemoteField::ALL
                    .iter()
                    .map(|f| {
                        let v = match f {
                            RemoteField::Vendor => low.vendor,
                            RemoteField::Product => low.product,
                            RemoteField::RevisionLow => low.revision,
                            RemoteField::RevisionHigh => high.revision,
                            RemoteField::SerialLow => low.serial,
                            RemoteField::SerialHigh => high.serial,
                        };
                        Request::IdentifyRemote(*f, v)
                    })
                    .collect(),
                Some(Expect::IdentifySlave),
            ),
            Command::IdentifyNonConfigured => (
                vec![Request::IdentifyNonConfigured],
                Some(Expect::IdentifyNonConfigured),
            ),
            Command::Fastscan => {
                self.scan_steps = 0;
                (Vec::new(), Some(Expect::IdentifySlave))
            }
        };
        out.extend(requests.iter().map(Request::encode));
        let Some(expect) = expect else {
            return Ok(Some(Outcome::Done));
        };
        let mut r = Running {
            command,
            expect: Some(expect),
            deadline: now,
            waited: 0,
            answers: 0,
            first: None,
            scan: None,
        };
        if command == Command::Fastscan {
            self.scan_question(&mut r, ScanStep::Reset, [0; 4], now, out);
        } else {
            r.waited = self.cfg.timeout;
            r.deadline = now + self.cfg.timeout;
        }
        self.running = Some(r);
        Ok(None)
    }

    /// Sends the fastscan question of `step` and waits for it.
    fn scan_question(
        &mut self,
        r: &mut Running,
        step: ScanStep,
        id: [u32; 4],
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) {
        let q = match step {
            ScanStep::Reset => Request::Fastscan {
                id: 0,
                bit_checked: FASTSCAN_CONFIRM,
                sub: 0,
                next: 0,
            },
            ScanStep::Bit { sub, bit } => Request::Fastscan {
                id: id[usize::from(sub)],
                bit_checked: bit,
                sub,
                next: sub,
            },
            ScanStep::Confirm { sub } => Request::Fastscan {
                id: id[usize::from(sub)],
                bit_checked: 0,
                sub,
                next: (sub + 1) & 3,
            },
        };
        out.push(q.encode());
        self.scan_steps += 1;
        r.scan = Some((step, id));
        r.answers = 0;
        r.first = None;
        r.waited = self.cfg.scan_timeout;
        r.deadline = now + self.cfg.scan_timeout;
    }

    /// Feeds a received frame; returns the outcome when it ends the service.
    pub fn handle(
        &mut self,
        frame: &CanFrame,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) -> Option<Result<Outcome, LssError>> {
        if frame.id() != SLAVE_TO_MASTER {
            return None;
        }
        let resp = match Response::decode(frame) {
            Ok(r) => r,
            Err(LssFrameError::WrongId { .. }) => return None,
            Err(_) => {
                self.stray += 1;
                return None;
            }
        };
        let Some(r) = self.running.as_mut() else {
            self.stray += 1;
            return None;
        };
        if !r.expect.is_some_and(|e| e.matches(&resp)) {
            self.stray += 1;
            return None;
        }
        r.answers += 1;
        if r.first.is_none() {
            r.first = Some(resp);
            // Every answer a question causes must be in before the next question goes out,
            // or a late twin of this one would be taken for an answer to that one.
            r.deadline = r.deadline.min(now + self.cfg.settle);
        }
        if r.deadline <= now {
            return self.poll(now, out);
        }
        None
    }

    /// Ends a wait that is due; returns the outcome when the service is over.
    pub fn poll(
        &mut self,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) -> Option<Result<Outcome, LssError>> {
        let mut r = self.running?;
        if now < r.deadline {
            return None;
        }
        let result = match r.scan {
            Some((step, id)) => match self.scan_next(&mut r, step, id, now, out) {
                None => {
                    self.running = Some(r);
                    return None;
                }
                Some(res) => res,
            },
            None => self.conclude(&r),
        };
        self.running = None;
        Some(result)
    }

    /// A fastscan step is over (answered or silent): the next question, or the end.
    fn scan_next(
        &mut self,
        r: &mut Running,
        step: ScanStep,
        mut id: [u32; 4],
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) -> Option<Result<Outcome, LssError>> {
        let answered = r.answers > 0;
        let next = match step {
            ScanStep::Reset if !answered => return Some(Ok(Outcome::Found(None))),
            ScanStep::Reset => ScanStep::Bit { sub: 0, bit: 31 },
            ScanStep::Bit { sub, bit } => {
                if !answered {
                    id[usize::from(sub)] |= 1 << bit;
                }
                if bit == 0 {
                    ScanStep::Confirm { sub }
                } else {
                    ScanStep::Bit { sub, bit: bit - 1 }
                }
            }
            ScanStep::Confirm { sub } => {
                if !answered {
                    return Some(Err(LssError::FastscanLost {
                        part: Part::ALL[usize::from(sub)],
                        value: id[usize::from(sub)],
                    }));
                }
                if sub == 3 {
                    if r.answers > 1 {
                        return Some(Err(LssError::SeveralAnswered {
                            service: Service::Fastscan,
                            count: r.answers,
                            hint: ": devices with the same LSS address (vendor, product, \
                                   revision, serial) cannot be told apart by LSS; power all \
                                   but one off, or give them distinct serial numbers",
                        }));
                    }
                    return Some(Ok(Outcome::Found(Some(Address::from_parts(id)))));
                }
                ScanStep::Bit {
                    sub: sub + 1,
                    bit: 31,
                }
            }
        };
        self.scan_question(r, next, id, now, out);
        None
    }

    /// The outcome of a service that waited for one answer.
    fn conclude(&self, r: &Running) -> Result<Outcome, LssError> {
        let service = r.command.service();
        let Some(first) = r.first else {
            return match r.command {
                Command::IdentifyRemote { .. } | Command::IdentifyNonConfigured => {
                    Ok(Outcome::Present(false))
                }
                _ => Err(LssError::Timeout {
                    service,
                    after: r.waited,
                    hint: match r.command {
                        Command::SwitchSelective(_) => {
                            ": no slave has that address (or it is not on the bus)"
                        }
                        _ => ": no slave is in configuration (or it is not on the bus)",
                    },
                }),
            };
        };
        if matches!(
            r.command,
            Command::IdentifyRemote { .. } | Command::IdentifyNonConfigured
        ) {
            // Any number of slaves may match an identification.
            return Ok(Outcome::Present(true));
        }
        if r.answers > 1 {
            return Err(LssError::SeveralAnswered {
                service,
                count: r.answers,
                hint: ": more than one slave is in configuration (two devices with one LSS \
                       address, or a switch global left them so)",
            });
        }
        let refused = |code: ErrorCode| {
            if code.is_ok() {
                Ok(Outcome::Done)
            } else {
                Err(LssError::Refused {
                    service,
                    code,
                    meaning: error_meaning(service, code),
                })
            }
        };
        match first {
            Response::ConfigureNodeId(e) | Response::ConfigureBitTiming(e) | Response::Store(e) => {
                refused(e)
            }
            Response::Identity(_, v) => Ok(Outcome::Identity(v)),
            Response::NodeId(n) => Ok(Outcome::NodeId(n)),
            Response::SwitchSelective => Ok(Outcome::Done),
            Response::IdentifySlave | Response::IdentifyNonConfiguredSlave => {
                Ok(Outcome::Present(true))
            }
        }
    }

    /// When [`LssMaster::poll`] must next be called.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        self.running.map(|r| r.deadline)
    }
}
