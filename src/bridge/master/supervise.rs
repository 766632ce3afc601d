//! The master's one call into [`crate::bridge::supervisor`] per computed cycle: what the master
//! is doing (its phase and the stop's stage) as an [`Activity`], the commanded targets, and a
//! trip turned into [`Fault::Supervision`] (the fault's quick stop uses the drives' ramp,
//! 0x605A/0x6085 of the boot plan); and a drive that reports it limited the bridge's command
//! (statusword bit 11) turned into [`Fault::DriveLimited`].

use super::event::{EventKind, Fault};
use super::{DriveCommand, Master, Measured, Phase};
use crate::bridge::supervisor::{Activity, Inputs, Verdict};
use crate::canopen::Monotonic;

impl Master {
    /// What the master is doing at `sync_at`, as the supervisor sees it.
    fn activity(&self, sync_at: Monotonic) -> Activity {
        match self.phase {
            Phase::Running => Activity::Commanding,
            Phase::Stopping => {
                let hold = self
                    .stop_at
                    .is_some_and(|s| sync_at.saturating_since(s) < self.opts.stop_hold_us);
                if hold && !self.releasing {
                    Activity::Commanding
                } else {
                    Activity::Holding
                }
            }
            Phase::Disabled => Activity::Holding,
            _ => Activity::Idle,
        }
    }

    /// Runs the supervisor on this cycle and faults on a trip (or, observing, logs the first).
    pub(super) fn supervise(
        &mut self,
        now: Monotonic,
        sync_at: Monotonic,
        meas: &Measured,
        cmd: &DriveCommand,
    ) {
        let activity = self.activity(sync_at);
        let status = self.ctl.status();
        // A joint is supervised for its torque sensor when its drive has one in the cycle
        // (`Measured::torque_sensor`, from the drive's layout) and the controller feeds it back.
        let mut torque_sensor = meas.torque_sensor;
        for s in &mut torque_sensor {
            *s &= status.torque_feedback;
        }
        let csp = self.setup.mode == crate::canopen::cia402::word::ModeOfOperation::CSP;
        let targets = match cmd.position {
            Some((theta, _)) if csp => theta,
            _ => status.reference.q,
        };
        let verdict = self.supervisor.check(&Inputs {
            at_us: sync_at.as_micros(),
            activity,
            meas,
            q: &status.estimate.q,
            qd: &status.estimate.qd,
            q_ref: &status.reference.q,
            targets: &targets,
            motor_targets: csp && cmd.position.is_some(),
            torque_sensor,
        });
        let Verdict::Trip(t) = verdict else {
            return;
        };
        let Some(node) = self.nodes.get(t.joint).map(|n| n.id.get()) else {
            return;
        };
        let fault = Fault::Supervision {
            node,
            check: t.check,
            value: t.value,
            limit: t.limit,
            for_ms: t.for_ms,
        };
        self.supervision_fault(now, node, fault);
    }

    /// A drive's statusword in Running with bit 11 (internal limit active): the drive clamped a
    /// target or cut the torque the bridge asked for, the second line behind the supervisor.
    pub(super) fn drive_limited(&mut self, now: Monotonic, node: u8, statusword: u16) {
        self.supervision_fault(now, node, Fault::DriveLimited { node, statusword });
    }

    /// A supervision fault acted on, or, observing, the first of a run logged.
    fn supervision_fault(&mut self, now: Monotonic, node: u8, fault: Fault) {
        if self.opts.observe_supervision {
            if !self.observed_trip {
                self.observed_trip = true;
                self.log(now, Some(node), EventKind::SupervisionObserved { fault });
            }
            return;
        }
        self.enter_fault(now, fault);
    }
}
