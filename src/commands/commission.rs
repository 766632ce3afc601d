//! `urcan commission`: gives new drives (no node-ID, CiA 305 LSS) the node-IDs and the bit rate
//! of a config, stores them in the drives, resets them and checks the result with `urcan
//! scan`'s code.
//!
//! The steps, each on the one tokio driver ([`crate::driver::drive`]) with the sans-IO master
//! [`LssMaster`]:
//!
//! 1. NMT reset communication to every node (not with `--dry-run`): a drive configured and
//!    stored by an interrupted run takes its node-ID now, so a run again sees it as done.
//! 2. SDO scan of every node-ID ([`scan::scan`]): which node-IDs are taken, and by whom.
//! 3. Switch state global to waiting (a drive an interrupted run left in LSS configuration
//!    takes part in fastscan again), then fastscan until no non-configured drive answers. Each drive found is assigned to the joint
//!    whose `[[joints]] serial` is its serial number (or, only with `--assign-in-order`, to the
//!    next joint without a drive), then given the joint's node-ID and the config's bit rate and
//!    told to store them. A drive that cannot be assigned (no joint for it, its joint's node-ID
//!    taken by another device, a refusal) is *parked*: given a pending node-ID that is not
//!    stored, only so that the next fastscan passes it by, and set back to 0xFF at the end.
//!    With `--dry-run` every drive is parked: nothing is stored, nothing reset.
//! 4. NMT reset communication: the drives boot at their new node-IDs.
//! 5. SDO scan of the joints' node-IDs and [`scan::check`] against the config.
//!
//! A new bit rate (`--current-bitrate` other than the config's `bus.bitrate`) is configured
//! and stored, in the drives found and in those already at their node-ID, but never activated
//! (CiA 305's activate bit timing): the drives keep the current rate until they are powered off
//! and on, and the report says so. urcan cannot retune the interface it runs on, and an
//! activation reaches only the LSS slaves in configuration, unconfirmed, so a device that
//! missed it or has no LSS would be left at the old rate on a bus at the new one
//! (docs/drives.md).
//!
//! Every outcome is a row of the report (identity → joint → node-ID → what happened); the
//! command fails, after printing it, if any joint is left without its drive or any drive was
//! refused, lost or left unassigned. Ctrl-C prints the report as far as it got.

use std::fmt::Write as _;
use std::io::Write;

use serde::Serialize;

use super::scan;
use super::CommandError;
use crate::bridge::identity::ExpectedIdentity;
use crate::bus::{Bus, BusErrorKind};
use crate::canopen::lss::master::{Command, LssError, LssMaster, MasterConfig, Outcome};
use crate::canopen::lss::{self, Address, Mode};
use crate::canopen::nmt::{NmtCommand, NmtCommandKind};
use crate::canopen::{CanFrame, Monotonic};
use crate::config::Config;
use crate::driver::{drive, Clock, Peer, Service};

/// Arguments of `urcan commission`.
#[derive(Debug, Clone, clap::Args)]
pub struct CommissionArgs {
    /// CAN interface (SocketCAN), e.g. vcan0.
    #[arg(long)]
    pub iface: String,
    /// Preset or config file: the joints' node-IDs and serials, and the bit rate.
    #[arg(long, visible_alias = "model")]
    pub config: String,
    /// Find the drives and show what would be done; store nothing, reset nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// One JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Give drives whose serial no joint names to the joints without a drive, in the order
    /// found (lowest LSS address first) — only when the config names no serials.
    #[arg(long)]
    pub assign_in_order: bool,
    /// How long an LSS service waits for its answer, ms.
    #[arg(long, default_value_t = 1000)]
    pub lss_timeout_ms: u32,
    /// How long a fastscan step waits before silence counts as "no", ms.
    #[arg(long, default_value_t = 100)]
    pub step_timeout_ms: u32,
    /// After the first answer to an LSS request, how long further answers are counted, ms.
    /// Longer where the devices answer far apart (several on a slow gateway, emulated drives
    /// in separate processes): an answer later than this is taken for the next question's.
    #[arg(long, default_value_t = 10)]
    pub settle_ms: u32,
    /// How long the SDO scans wait for each answer, ms.
    #[arg(long, default_value_t = 200)]
    pub sdo_timeout_ms: u32,
    /// The bit rate the drives and the interface run at now, bit/s, when it is not the
    /// config's `bus.bitrate`: the drives are given and store the config's rate, keep running
    /// at this one, and take the new one when powered off and on (no activate bit timing).
    #[arg(long)]
    pub current_bitrate: Option<u32>,
}

/// What the run options are, apart from the interface.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Store and reset nothing.
    pub dry_run: bool,
    /// `--assign-in-order`.
    pub assign_in_order: bool,
    /// The LSS master's timing.
    pub lss: MasterConfig,
    /// The SDO scans' timeout, ms.
    pub sdo_timeout_ms: u32,
    /// How long drives are given to boot after an NMT reset, ms.
    pub boot_wait_ms: u64,
    /// `--current-bitrate`: the rate the bus runs at now, if not the config's.
    pub current_bitrate: Option<u32>,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            dry_run: false,
            assign_in_order: false,
            lss: MasterConfig::default(),
            sdo_timeout_ms: 200,
            boot_wait_ms: 300,
            current_bitrate: None,
        }
    }
}

/// What became of one drive or joint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Given its joint's node-ID and bit rate, stored (and, after the reset, found there).
    Commissioned,
    /// `--dry-run`: would be given this node-ID.
    WouldCommission,
    /// Already at its joint's node-ID with the joint's identity.
    AlreadyThere,
    /// Found by fastscan, but no joint is for it.
    Unassigned(String),
    /// Its joint's node-ID is taken by another device: not overwritten.
    NodeIdTaken(String),
    /// The drive refused (the LSS error) or the service failed.
    Failed(String),
    /// A joint with no drive found for it.
    Missing,
}

impl Status {
    fn ok(&self) -> bool {
        matches!(
            self,
            Status::Commissioned | Status::WouldCommission | Status::AlreadyThere
        )
    }
}

/// One row of the report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Row {
    /// The drive's LSS address (`None` for a joint without a drive).
    pub identity: Option<Address>,
    /// The joint (1-based) it is for.
    pub joint: Option<usize>,
    /// Its node-ID (given, or already had).
    pub node_id: Option<u8>,
    /// What happened.
    pub status: Status,
}

/// The whole run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    /// One row per drive found and per joint without one.
    pub rows: Vec<Row>,
    /// Findings that are not a row (a lost fastscan, a failed verification, an interruption).
    pub problems: Vec<String>,
    /// Fastscan questions sent in all.
    pub fastscan_steps: u32,
    /// The verification after the reset: what `urcan scan --config` says is wrong (empty:
    /// the bus is the configured arm). `None`: not run.
    pub verified: Option<Vec<String>>,
    /// `--current-bitrate` other than the config's: (now, stored), bit/s. The drives run at
    /// the first until they are powered off and on, so the report tells the user to do that.
    pub bit_rate_change: Option<(u32, u32)>,
}

impl Report {
    /// Everything that keeps the arm from being commissioned.
    pub fn failures(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .rows
            .iter()
            .filter(|r| !r.status.ok())
            .map(row_text)
            .collect();
        v.extend(self.problems.iter().cloned());
        if let Some(p) = &self.verified {
            v.extend(p.iter().map(|p| format!("after the reset: {p}")));
        }
        v
    }
}

fn row_text(r: &Row) -> String {
    let who = match (&r.identity, r.joint) {
        (Some(a), _) => format!("drive serial 0x{:08X}", a.serial),
        (None, Some(j)) => format!("joint {j}"),
        (None, None) => "?".into(),
    };
    format!("{who}: {}", status_text(&r.status))
}

fn status_text(s: &Status) -> String {
    match s {
        Status::Commissioned => "commissioned".into(),
        Status::WouldCommission => "would be commissioned (dry run)".into(),
        Status::AlreadyThere => "already commissioned".into(),
        Status::Unassigned(w) => format!("not assigned: {w}"),
        Status::NodeIdTaken(w) => format!("node-ID taken: {w}"),
        Status::Failed(w) => format!("FAILED: {w}"),
        Status::Missing => "MISSING: no drive found for it (not at its node-ID, not among the \
                             non-configured drives)"
            .into(),
    }
}

/// The report as a table.
pub fn write_table(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<10} {:<10} {:<10} {:<10}  {:<5} {:<4}  status",
        "vendor", "product", "revision", "serial", "joint", "node"
    );
    for row in &r.rows {
        let (v, p, rv, se) = match &row.identity {
            Some(a) => (
                format!("0x{:08X}", a.vendor),
                format!("0x{:08X}", a.product),
                format!("0x{:08X}", a.revision),
                format!("0x{:08X}", a.serial),
            ),
            None => ("-".into(), "-".into(), "-".into(), "-".into()),
        };
        let opt = |o: Option<String>| o.unwrap_or_else(|| "-".into());
        let _ = writeln!(
            s,
            "{v:<10} {p:<10} {rv:<10} {se:<10}  {:<5} {:<4}  {}",
            opt(row.joint.map(|j| j.to_string())),
            opt(row.node_id.map(|n| n.to_string())),
            status_text(&row.status)
        );
    }
    for p in &r.problems {
        let _ = writeln!(s, "problem: {p}");
    }
    let _ = writeln!(s, "fastscan: {} steps", r.fastscan_steps);
    if let Some((now, new)) = r.bit_rate_change {
        let _ = writeln!(
            s,
            "bit rate: the drives stored {} kbit/s and run at {} kbit/s until they are powered \
             off and on; then set the interface to {new} bit/s (`ip link set IF type can \
             bitrate {new}`)",
            new / 1000,
            now / 1000
        );
    }
    match &r.verified {
        Some(p) if p.is_empty() => {
            let _ = writeln!(
                s,
                "verified: every joint answers at its node-ID with its identity"
            );
        }
        Some(p) => {
            for x in p {
                let _ = writeln!(s, "verification: {x}");
            }
        }
        None => {}
    }
    s
}

/// One LSS service (or a raw frame) on the tokio driver.
struct Call<'a> {
    master: &'a mut LssMaster,
    command: Option<Command>,
    /// Frames to send at start (an NMT command), with no answer awaited.
    raw: Vec<CanFrame>,
    result: Option<Result<Outcome, LssError>>,
    failed: Option<String>,
}

impl Peer for Call<'_> {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        if let Some(r) = self.master.handle(frame, now, out) {
            self.result = Some(r);
        }
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        if let Some(r) = self.master.poll(now, out) {
            self.result = Some(r);
        }
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.master.next_deadline()
    }
    fn bus_condition(&mut self, kind: &BusErrorKind, _now: Monotonic) {
        tracing::warn!("bus error: {kind}");
    }
    fn send_failed(&mut self, frame: &CanFrame, _now: Monotonic) {
        self.failed.get_or_insert_with(|| {
            format!("sending {frame} failed: the transmit queue stayed full")
        });
    }
    fn finished(&self) -> bool {
        self.result.is_some()
            || self.failed.is_some()
            || (self.command.is_none() && !self.master.busy())
    }
}

impl Service for Call<'_> {
    type Input = std::convert::Infallible;
    fn start(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        out.append(&mut self.raw);
        if let Some(c) = self.command.take() {
            match self.master.start(c, now, out) {
                Ok(Some(o)) => self.result = Some(Ok(o)),
                Ok(None) => {}
                Err(e) => self.result = Some(Err(e)),
            }
        }
    }
    fn stop(&mut self, _now: Monotonic, _out: &mut Vec<CanFrame>) {}
}

/// The LSS master and the bus it runs on.
pub struct Link<'a> {
    bus: &'a Bus,
    master: LssMaster,
}

impl<'a> Link<'a> {
    /// A master on `bus`.
    pub fn new(bus: &'a Bus, cfg: MasterConfig) -> Self {
        Self {
            bus,
            master: LssMaster::new(cfg),
        }
    }

    /// Runs one service to its end.
    pub async fn call(&mut self, c: Command) -> Result<Outcome, CommandError> {
        let r = self.run(Some(c), Vec::new()).await?;
        r.ok_or_else(|| CommandError::msg("the LSS service ended without a result"))?
            .map_err(CommandError::msg)
    }

    /// Sends frames without awaiting anything (an NMT command).
    pub async fn send(&mut self, frames: Vec<CanFrame>) -> Result<(), CommandError> {
        self.run(None, frames).await.map(|_| ())
    }

    async fn run(
        &mut self,
        command: Option<Command>,
        raw: Vec<CanFrame>,
    ) -> Result<Option<Result<Outcome, LssError>>, CommandError> {
        let mut call = Call {
            master: &mut self.master,
            command,
            raw,
            result: None,
            failed: None,
        };
        let mut clock = Clock::wall();
        drive(
            &mut call,
            self.bus,
            &mut clock,
            std::future::pending(),
            None,
        )
        .await
        .map_err(CommandError::msg)?;
        if let Some(f) = call.failed {
            return Err(CommandError(f));
        }
        Ok(call.result)
    }

    /// Fastscan questions sent by the last fastscan.
    pub fn scan_steps(&self) -> u32 {
        self.master.scan_steps()
    }
}

fn expected_matches(want: &ExpectedIdentity, a: &Address) -> bool {
    want.mismatches(a.parts().map(Some)).is_empty()
}

/// A pending node-ID for a parked drive: never stored, never made active (the drive is set
/// back to 0xFF before the reset), only there to keep it out of the next fastscan.
const PARKING_NODE_ID: u8 = 127;

/// Runs the commissioning on `bus`, adding to `report` as it goes (so that an interrupted run
/// still has what it did).
pub async fn commission(
    bus: &Bus,
    cfg: &Config,
    opts: &Options,
    report: &mut Report,
) -> Result<(), CommandError> {
    let expected = scan::expected_identities(cfg)?;
    let bit_rate = cfg.bus.bitrate;
    if lss::bit_timing_index(bit_rate).is_none() {
        return Err(CommandError(format!(
            "bus.bitrate = {bit_rate}: LSS can give only the bit rates of CiA 305's table \
             (1000, 800, 500, 250, 125, 50, 20, 10 kbit/s)"
        )));
    }
    if opts.assign_in_order && cfg.joints.iter().any(|j| j.serial.is_some()) {
        return Err(CommandError::msg(
            "--assign-in-order with [[joints]] serial in the config: drives are assigned by \
             serial, or in the order found, not both",
        ));
    }
    let change = match opts.current_bitrate {
        Some(now) if now != bit_rate => {
            if lss::bit_timing_index(now).is_none() {
                return Err(CommandError(format!(
                    "--current-bitrate {now}: not a bit rate of CiA 305's table (1000, 800, \
                     500, 250, 125, 50, 20, 10 kbit/s)"
                )));
            }
            report.bit_rate_change = Some((now, bit_rate));
            true
        }
        _ => false,
    };
    let mut link = Link::new(bus, opts.lss);
    let reset = NmtCommand {
        kind: NmtCommandKind::ResetCommunication,
        target: None,
    }
    .encode();
    let boot = std::time::Duration::from_millis(opts.boot_wait_ms);
    if !opts.dry_run {
        link.send(vec![reset]).await?;
        tokio::time::sleep(boot).await;
    }
    let all: Vec<u8> = (1..=127).collect();
    let present = scan::scan(bus, &all, opts.sdo_timeout_ms).await?;
    // Joints whose drive is already at their node-ID.
    let mut done = vec![false; cfg.joints.len()];
    for (j, joint) in cfg.joints.iter().enumerate() {
        if let Some(f) = present.iter().find(|f| f.node == joint.node_id) {
            let ids = f.identity_values();
            if expected[j].mismatches(ids).is_empty() && ids.iter().all(Option::is_some) {
                done[j] = true;
                report.rows.push(Row {
                    identity: Some(Address::from_parts(ids.map(|v| v.unwrap_or(0)))),
                    joint: Some(j + 1),
                    node_id: Some(joint.node_id),
                    status: Status::AlreadyThere,
                });
            }
        }
    }
    // A drive an interrupted run left in LSS configuration would not take part in fastscan
    // (CiA 305: only slaves in LSS waiting do): every slave to waiting first.
    link.call(Command::SwitchGlobal(Mode::Waiting)).await?;
    if change && !opts.dry_run {
        // Drives already at their node-ID need the new bit rate too, or after the power cycle
        // they would be the only ones left at the old one.
        for row in report.rows.iter_mut() {
            let Some(a) = row.identity else { continue };
            if let Err(e) = restore_bit_rate(&mut link, a, bit_rate).await {
                row.status = Status::Failed(format!(
                    "at its node-ID, but could not be given {} kbit/s: {e}",
                    bit_rate / 1000
                ));
            }
        }
    }
    let mut parked: Vec<Address> = Vec::new();
    let mut seen: Vec<Address> = Vec::new();
    let mut configured = 0usize;
    loop {
        let scanned = link.call(Command::Fastscan).await;
        report.fastscan_steps += link.scan_steps();
        let found = match scanned {
            Ok(Outcome::Found(Some(a))) => a,
            Ok(_) => break,
            Err(e) => {
                report.problems.push(e.0);
                // Whatever the scan left in configuration goes back to waiting.
                let _ = link.call(Command::SwitchGlobal(Mode::Waiting)).await;
                break;
            }
        };
        if seen.contains(&found) {
            report.problems.push(format!(
                "{found} was found again after it was configured: it keeps no pending node-ID, \
                 so the scan cannot pass it by; stopped here"
            ));
            let _ = link.call(Command::SwitchGlobal(Mode::Waiting)).await;
            break;
        }
        seen.push(found);
        // Which joint is it for?
        let by_serial = (0..cfg.joints.len()).find(|&j| {
            expected[j].serial.is_some() && expected_matches(&expected[j], &found) && !done[j]
        });
        let joint = by_serial.or_else(|| {
            opts.assign_in_order
                .then(|| {
                    (0..cfg.joints.len())
                        .find(|&j| !done[j] && expected_matches(&expected[j], &found))
                })
                .flatten()
        });
        let mut row = Row {
            identity: Some(found),
            joint: joint.map(|j| j + 1),
            node_id: joint.map(|j| cfg.joints[j].node_id),
            status: Status::Missing,
        };
        let mut park = true;
        match joint {
            None => {
                row.status = Status::Unassigned(if cfg.joints.iter().any(|j| j.serial.is_some()) {
                    "no [[joints]] serial names it".into()
                } else if opts.assign_in_order {
                    "more drives than joints without a drive".into()
                } else {
                    "the config names no serials: give each joint its drive's serial, or run \
                     with --assign-in-order"
                        .into()
                });
            }
            Some(j) => {
                let node = cfg.joints[j].node_id;
                if let Some(other) = present.iter().find(|f| f.node == node) {
                    let ids = other.identity_values();
                    let serial = ids[3].map_or("unreadable".to_string(), |s| format!("0x{s:08X}"));
                    row.status = Status::NodeIdTaken(format!(
                        "node {node} is already another device's (serial {serial}); not \
                         overwritten"
                    ));
                } else if opts.dry_run {
                    row.status = Status::WouldCommission;
                    done[j] = true;
                } else {
                    // Until the drive has confirmed all three, an interruption leaves it
                    // holding the node-ID (pending, perhaps stored): the report says so.
                    report.rows.push(Row {
                        status: Status::Failed(format!(
                            "interrupted while it was being given node-ID {node}: it may hold \
                             it (pending, perhaps stored); power it off and on, then run again \
                             (a node-ID never stored is gone at power-off and the drive is \
                             found unconfigured; one stored is found already commissioned)"
                        )),
                        ..row.clone()
                    });
                    let configured_now = configure(&mut link, node, bit_rate).await;
                    report.rows.pop();
                    match configured_now {
                        Ok(()) => {
                            row.status = Status::Commissioned;
                            done[j] = true;
                            park = false;
                            configured += 1;
                        }
                        Err(e) => row.status = Status::Failed(e),
                    }
                }
            }
        }
        if park {
            if let Err(e) = link.call(Command::ConfigureNodeId(PARKING_NODE_ID)).await {
                report.problems.push(format!(
                    "drive serial 0x{:08X} could not be left out of the next scan: {e}",
                    found.serial
                ));
            } else {
                parked.push(found);
            }
        }
        report.rows.push(row);
        link.call(Command::SwitchGlobal(Mode::Waiting)).await?;
    }
    // Parked drives back to "no node-ID".
    for a in &parked {
        let r = async {
            link.call(Command::SwitchSelective(*a)).await?;
            link.call(Command::ConfigureNodeId(lss::UNCONFIGURED))
                .await?;
            link.call(Command::SwitchGlobal(Mode::Waiting)).await
        }
        .await;
        if let Err(e) = r {
            report.problems.push(format!(
                "drive serial 0x{:08X} keeps a pending node-ID {PARKING_NODE_ID} (not stored): \
                 {e}; power it off and on before the next run",
                a.serial
            ));
        }
    }
    for (j, joint) in cfg.joints.iter().enumerate() {
        if !done[j]
            && !report
                .rows
                .iter()
                .any(|r| r.joint == Some(j + 1) && r.status.ok())
        {
            report.rows.push(Row {
                identity: None,
                joint: Some(j + 1),
                node_id: Some(joint.node_id),
                status: Status::Missing,
            });
        }
    }
    if opts.dry_run || configured == 0 {
        return Ok(());
    }
    link.send(vec![reset]).await?;
    tokio::time::sleep(boot).await;
    let nodes: Vec<u8> = cfg.joints.iter().map(|j| j.node_id).collect();
    let found = scan::scan(bus, &nodes, opts.sdo_timeout_ms).await?;
    report.verified = Some(scan::check(cfg, &expected, &found).problems());
    Ok(())
}

/// A new bit rate, stored, for the drive at `a` that keeps its node-ID.
async fn restore_bit_rate(link: &mut Link<'_>, a: Address, bit_rate: u32) -> Result<(), String> {
    let r = async {
        link.call(Command::SwitchSelective(a)).await?;
        link.call(Command::ConfigureBitRate(bit_rate)).await?;
        link.call(Command::Store).await
    }
    .await;
    let _ = link.call(Command::SwitchGlobal(Mode::Waiting)).await;
    r.map(|_| ()).map_err(|e| e.0)
}

/// Node-ID, bit rate, store, for the drive in configuration; the error says which step failed.
async fn configure(link: &mut Link<'_>, node: u8, bit_rate: u32) -> Result<(), String> {
    for c in [
        Command::ConfigureNodeId(node),
        Command::ConfigureBitRate(bit_rate),
        Command::Store,
    ] {
        link.call(c).await.map_err(|e| e.0)?;
    }
    Ok(())
}

/// `urcan commission`: runs [`commission`] on the interface and prints the report; fails when
/// anything is left undone.
pub async fn run(
    bus: &Bus,
    cfg: &Config,
    opts: &Options,
    json: bool,
    out: &mut dyn Write,
    interrupt: impl std::future::Future<Output = ()>,
) -> Result<(), CommandError> {
    let mut report = Report::default();
    let result = tokio::select! {
        r = commission(bus, cfg, opts, &mut report) => r,
        _ = interrupt => Err(CommandError::msg(
            "interrupted: drives marked commissioned above have stored their node-ID but may \
             not have been reset; run `urcan commission` again (it resets first and sees them)",
        )),
    };
    if let Err(e) = &result {
        report.problems.push(e.0.clone());
    }
    if json {
        writeln!(
            out,
            "{}",
            serde_json::to_string(&report).expect("serialisable")
        )?;
    } else {
        write!(out, "{}", write_table(&report))?;
    }
    let f = report.failures();
    if f.is_empty() {
        Ok(())
    } else {
        Err(CommandError(format!(
            "commissioning incomplete: {}",
            f.join("; ")
        )))
    }
}

/// `urcan commission` from its arguments: opens SocketCAN, Ctrl-C interrupts.
#[cfg(target_os = "linux")]
pub fn main(a: &CommissionArgs, out: &mut dyn Write) -> Result<(), CommandError> {
    let cfg = Config::from_model_arg(&a.config)?;
    let opts = Options {
        dry_run: a.dry_run,
        assign_in_order: a.assign_in_order,
        lss: MasterConfig {
            timeout: u64::from(a.lss_timeout_ms) * 1000,
            scan_timeout: u64::from(a.step_timeout_ms) * 1000,
            settle: u64::from(a.settle_ms) * 1000,
        },
        sdo_timeout_ms: a.sdo_timeout_ms,
        current_bitrate: a.current_bitrate,
        ..Options::default()
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let bus = Bus::socketcan(&a.iface).map_err(CommandError::msg)?;
        let stop = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        run(&bus, &cfg, &opts, a.json, out, stop).await
    })
}

/// `urcan commission` needs SocketCAN, which exists only on Linux.
#[cfg(not(target_os = "linux"))]
pub fn main(a: &CommissionArgs, _out: &mut dyn Write) -> Result<(), CommandError> {
    Err(CommandError::msg(format!(
        "cannot open {}: SocketCAN is Linux-only",
        a.iface
    )))
}
