//! The boot and SDO-plan runner: each node's configuration (the steps of
//! [`crate::bridge::plan`]) run one transfer at a time, with checks, read-back and retries, and
//! the heartbeat-consumer release at the end of a stop (the same runner with a one-step plan).
//!
//! Retry rule: a broken exchange (timeout, a stale answer from before a reset) is retried
//! [`SDO_RETRIES`] times; a device's refusal (an abort) is final — the device understood and
//! said no, asking again would only hide it.

use super::event::{ConfigFailure, EventKind, Fault, SdoFailure};
use super::Master;
use crate::bridge::layout::TxSample;
use crate::bridge::plan::SdoStep;
use crate::canopen::cia402::sequencer::Sequencer;
use crate::canopen::sdo::client::{ClientStep, Outcome};
use crate::canopen::{CanFrame, Micros, Monotonic, NodeId};
use std::sync::Arc;

/// How often a broken SDO exchange is retried before the configuration fails.
pub const SDO_RETRIES: u32 = 2;

/// Where one node is in the boot.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum NodePhase {
    WaitBootUp,
    Sdo { idx: usize, busy: bool },
    Configured,
    Started,
    Enabled,
}

/// The master's view of one node.
#[derive(Debug, Clone)]
pub(super) struct NodeCtl {
    pub id: NodeId,
    pub phase: NodePhase,
    /// Shared, not owned: a plan never changes once made (it is replaced whole), and a
    /// master is cloned with all six nodes' plans (the `bus_peers` fuzz target forks one per
    /// input; ~700 steps with their byte vectors were most of the cost).
    pub plan: Arc<[SdoStep]>,
    /// The configuration plan, kept while `plan` holds the release step of a stop.
    pub config_plan: Arc<[SdoStep]>,
    pub retries: u32,
    /// The value the last [`SdoStep::Check`] uploaded: a [`crate::bridge::plan::Check::Ratio`]
    /// divides it by its own.
    pub last_checked: Option<u32>,
    pub seq: Sequencer,
    pub statusword: Option<u16>,
    pub tpdo: Option<TxSample>,
    pub fresh: bool,
    pub consecutive_missing: u32,
    /// The plan restarts at this time: a transfer was cancelled under it, and its answer may
    /// still be on the way (see [`STALE_ANSWER_US`]).
    pub sdo_resume_at: Option<Monotonic>,
}

/// How long a node's plan waits after its running transfer was cancelled by a boot-up before
/// it starts again. The node may have answered the cancelled request after it booted (the
/// master read a boot-up late, when the node had already booted once more): started at once,
/// the new first request (the same object) would take that stale answer for its own, and from
/// then on every answer would belong to the previous request — each step failing once and
/// retried (seen with the emulator powered on while the master's NMT reset was in flight).
/// An answer comes within a round trip; while the plan waits, it finds no transfer and is
/// dropped.
pub const STALE_ANSWER_US: Micros = 20_000;

impl NodeCtl {
    pub fn new(id: NodeId, plan: Vec<SdoStep>, seq: Sequencer) -> Self {
        let plan: Arc<[SdoStep]> = plan.into();
        Self {
            id,
            phase: NodePhase::WaitBootUp,
            config_plan: Arc::clone(&plan),
            plan,
            retries: 0,
            last_checked: None,
            seq,
            statusword: None,
            tpdo: None,
            fresh: false,
            consecutive_missing: 0,
            sdo_resume_at: None,
        }
    }
}

impl Master {
    /// Starts node `i`'s configuration from its first step.
    pub(super) fn begin_sdo(&mut self, i: usize, now: Monotonic, out: &mut Vec<CanFrame>) {
        let id = self.nodes[i].id.get();
        let cancelled = self.sdo.is_busy(id);
        if cancelled {
            // The node reset under a running transfer: it has forgotten it, so no abort is sent.
            let _ = self
                .sdo
                .cancel(id, crate::canopen::abort::AbortCode::GeneralError);
        }
        if !self.releasing {
            self.nodes[i].plan = self.nodes[i].config_plan.clone();
        }
        self.nodes[i].retries = 0;
        self.nodes[i].phase = NodePhase::Sdo {
            idx: 0,
            busy: false,
        };
        if cancelled {
            self.nodes[i].sdo_resume_at = Some(now + STALE_ANSWER_US);
        } else {
            self.nodes[i].sdo_resume_at = None;
            self.advance_sdo(i, now, out);
        }
    }

    /// Restarts the plans whose wait after a cancelled transfer is over.
    pub(super) fn resume_sdo(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        for i in 0..self.nodes.len() {
            if self.nodes[i].sdo_resume_at.is_some_and(|t| now >= t) {
                self.nodes[i].sdo_resume_at = None;
                self.advance_sdo(i, now, out);
            }
        }
    }

    /// A stop's last step: switch each booted drive's heartbeat consumer of this master off
    /// (0x1016:01 = 0) so that it does not fault when the master leaves.
    pub(super) fn begin_release(
        &mut self,
        nodes: &[usize],
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) {
        for &i in nodes {
            self.nodes[i].plan = Arc::from([SdoStep::Write {
                index: 0x1016,
                sub: 1,
                data: 0u32.to_le_bytes().to_vec(),
            }]);
            self.begin_sdo(i, now, out);
        }
    }

    /// Starts the node's next SDO step, or finishes its plan.
    fn advance_sdo(&mut self, i: usize, now: Monotonic, out: &mut Vec<CanFrame>) {
        let NodePhase::Sdo { idx, busy: false } = self.nodes[i].phase else {
            return;
        };
        let id = self.nodes[i].id.get();
        if idx >= self.nodes[i].plan.len() {
            if self.releasing {
                self.on_released(i, now, None);
                return;
            }
            self.nodes[i].phase = NodePhase::Configured;
            // 0x1017 is written: from the next heartbeat on, the configured watchdog.
            let ms = Self::heartbeat_timeout_ms(&self.cfg).min(u32::from(u16::MAX)) as u16;
            self.hb.set_timeout(self.nodes[i].id, ms);
            let transfers = self.nodes[i].plan.len();
            self.log(now, Some(id), EventKind::Configured { transfers });
            self.on_configured(i, now, out);
            return;
        }
        let (index, sub) = self.nodes[i].plan[idx].object();
        let r = match &self.nodes[i].plan[idx] {
            SdoStep::Check { .. } | SdoStep::Verify { .. } => {
                self.sdo.start_upload(id, index, sub, now)
            }
            SdoStep::Write { data, .. } => self.sdo.start_download(id, index, sub, data, now),
        };
        match r {
            Ok(f) => {
                out.push(f);
                self.nodes[i].phase = NodePhase::Sdo { idx, busy: true };
            }
            Err(e) => {
                let failure = SdoFailure::from_error(&e, id, index, sub);
                if self.releasing {
                    self.on_released(i, now, Some(failure));
                } else {
                    self.enter_fault(
                        now,
                        Fault::Configuration {
                            node: id,
                            failure: ConfigFailure::Sdo { failure },
                        },
                    );
                }
            }
        }
    }

    /// Completions from the SDO client: check, retry, advance, or fail.
    pub(super) fn on_sdo_step(
        &mut self,
        step: ClientStep,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) {
        out.extend(step.frames);
        for c in step.completions {
            let Some(i) = self.node_index(c.node) else {
                continue;
            };
            let NodePhase::Sdo { idx, busy: true } = self.nodes[i].phase else {
                continue;
            };
            let id = c.node;
            let step = self.nodes[i].plan[idx].clone();
            let (index, sub) = step.object();
            let ok: Result<(), ConfigFailure> = match (&step, c.result) {
                (_, Err(e)) => {
                    let failure = SdoFailure::from_error(&e, id, index, sub);
                    if !failure.is_device_answer() && self.nodes[i].retries < SDO_RETRIES {
                        self.nodes[i].retries += 1;
                        let attempt = self.nodes[i].retries;
                        self.log(
                            now,
                            Some(id),
                            EventKind::SdoRetry {
                                failure,
                                attempt,
                                of: SDO_RETRIES,
                            },
                        );
                        self.nodes[i].phase = NodePhase::Sdo { idx, busy: false };
                        self.advance_sdo(i, now, out);
                        continue;
                    }
                    Err(ConfigFailure::Sdo { failure })
                }
                (SdoStep::Check { what, check, .. }, Ok(Outcome::Upload(data))) => {
                    let previous = self.nodes[i].last_checked;
                    let mut b = [0u8; 4];
                    let n = data.len().min(4);
                    b[..n].copy_from_slice(&data[..n]);
                    self.nodes[i].last_checked = Some(u32::from_le_bytes(b));
                    check
                        .check(&data, previous)
                        .map_err(|reason| ConfigFailure::Check {
                            index,
                            sub,
                            what: what.to_string(),
                            reason,
                        })
                }
                (SdoStep::Verify { data: want, .. }, Ok(Outcome::Upload(got))) => {
                    if &got == want {
                        Ok(())
                    } else {
                        Err(ConfigFailure::ReadBack {
                            index,
                            sub,
                            wrote: want.clone(),
                            got,
                        })
                    }
                }
                (SdoStep::Write { .. }, Ok(Outcome::Download)) => Ok(()),
                (_, Ok(o)) => Err(ConfigFailure::Sdo {
                    failure: SdoFailure {
                        node: id,
                        index,
                        sub,
                        kind: super::event::SdoFailureKind::Protocol {
                            text: format!("unexpected SDO outcome {o:?}"),
                        },
                    },
                }),
            };
            match ok {
                Ok(()) => {
                    self.nodes[i].retries = 0;
                    if let SdoStep::Check { what, .. } = &step {
                        let what = what.to_string();
                        self.log(now, Some(id), EventKind::Checked { index, sub, what });
                    }
                    self.nodes[i].phase = NodePhase::Sdo {
                        idx: idx + 1,
                        busy: false,
                    };
                    self.advance_sdo(i, now, out);
                }
                Err(ConfigFailure::Sdo { failure }) if self.releasing => {
                    self.on_released(i, now, Some(failure))
                }
                Err(failure) => {
                    self.nodes[i].phase = NodePhase::Sdo { idx, busy: false };
                    self.enter_fault(now, Fault::Configuration { node: id, failure });
                }
            }
        }
    }

    /// A node's release write completed (or failed); stops once all have.
    fn on_released(&mut self, i: usize, now: Monotonic, err: Option<SdoFailure>) {
        let id = self.nodes[i].id.get();
        self.nodes[i].phase = NodePhase::Configured;
        if let Some(failure) = err {
            self.log(now, Some(id), EventKind::ReleaseFailed { failure });
        }
        if !self
            .nodes
            .iter()
            .any(|n| matches!(n.phase, NodePhase::Sdo { .. }))
        {
            self.complete_stop(now);
        }
    }
}
