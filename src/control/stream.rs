//! Live reference sources: the slot through which a *running* cycle takes its reference from
//! something that is not planned in advance — the jog engine, a replayed script.
//!
//! A planned [`super::Trajectory`] is a function of time. A streaming source is asked once per
//! bus cycle for the next reference, given the reference commanded in the previous cycle. It
//! must integrate from that commanded reference, never from the measured state: integrating
//! from the measurement feeds tracking error back into the command and drifts (the failure of
//! MoveIt Servo's jogging, moveit2 #3728 and #1857). The measurement is passed only so that a
//! source can supervise the lag between command and arm.

use super::{JointMeasurements, Reference};

/// A boxed copy of a source, for `Clone` on `Box<dyn ReferenceSource>`; implemented for
/// every `Clone` source.
pub trait CloneSource {
    /// A copy of this source, state included.
    fn clone_box(&self) -> Box<dyn ReferenceSource>;
}

impl<T: ReferenceSource + Clone + 'static> CloneSource for T {
    fn clone_box(&self) -> Box<dyn ReferenceSource> {
        Box::new(self.clone())
    }
}

impl Clone for Box<dyn ReferenceSource> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// Something that produces one joint reference per cycle.
///
/// `Send` so that a master owning one can be moved to the thread or task that drives it;
/// cloneable through [`CloneSource`] (every `Clone` source has it), so that a master can be
/// forked mid-stream.
pub trait ReferenceSource: Send + CloneSource {
    /// The reference for controller time `t` (s), `dt` (s) after the previous call.
    ///
    /// `last` is the reference the master commanded in the previous cycle (the starting point
    /// of the integration); `measured` is the latest estimate of the arm's state. The result
    /// must be finite; its `q_next` must be the reference one period ahead (CSP streams it).
    fn next(
        &mut self,
        t: f64,
        dt: f64,
        last: &Reference,
        measured: &JointMeasurements,
    ) -> Reference;

    /// True when the source is at standstill with nothing pending: the master may replace it
    /// by a hold.
    fn is_idle(&self) -> bool;

    /// A short name for telemetry and logs ("jog", "script").
    fn name(&self) -> &'static str;
}
