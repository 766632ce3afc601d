//! `urcan scan`: which nodes answer on a bus, what they are (0x1000 device type and profile,
//! 0x1018 identity, 0x1008 name), and, given a config, which configured joint each one is.
//!
//! The scan is a pure state machine ([`Scan`], a [`crate::driver::Peer`]): one [`SdoClient`]
//! talks to many server nodes at once (each node has its own COB-IDs 0x600+n/0x580+n), at most
//! [`IN_FLIGHT`] probes at a time so that a small transmit queue is not flooded. A node is
//! present when it answers the upload of 0x1000 at all (a value or an abort); it is then asked
//! for 0x1018:01..=04 and 0x1008, each read that the node refuses being reported as "not
//! readable: `<abort>`", never as a failure of the scan. [`check`] compares the result with a
//! config; [`write_table`]/[`to_json`] print it; [`run`] is the only part doing I/O.

use std::collections::{BTreeMap, VecDeque};
use std::fmt::Write as _;

use serde::Serialize;

use super::CommandError;
use crate::bridge::identity::{expected_identity, ExpectedIdentity};
use crate::bus::BusErrorKind;
use crate::canopen::eds::Eds;
use crate::canopen::sdo::client::{ClientConfig, ClientStep, Outcome, SdoClient};
use crate::canopen::sdo::SdoError;
use crate::canopen::{CanFrame, Micros, Monotonic};
use crate::config::Config;
use crate::driver::Peer;

/// Probes running at once. 16 keeps the queue of a real controller (often 10-64 frames) from
/// overflowing while a full scan of 127 absent nodes still takes only 8 timeouts.
pub const IN_FLIGHT: usize = 16;

/// The objects read of each node, in order; the first decides whether the node is there.
const READS: [(u16, u8); 6] = [
    (0x1000, 0),
    (0x1018, 1),
    (0x1018, 2),
    (0x1018, 3),
    (0x1018, 4),
    (0x1008, 0),
];

/// `--nodes`: a comma-separated list of node ids and ranges (`1-6,10,20-22`), each 1..=127.
/// The result is sorted and without repeats.
pub fn parse_nodes(s: &str) -> Result<Vec<u8>, String> {
    let id = |t: &str| -> Result<u8, String> {
        match t.trim().parse::<i64>() {
            Ok(n) if (1..=127).contains(&n) => Ok(n as u8),
            Ok(n) => Err(format!("node {n}: CANopen node ids are 1..=127")),
            Err(_) => Err(format!(
                "'{}': not a node id (expected e.g. 1-127 or 1,2,5-6)",
                t.trim()
            )),
        }
    };
    let mut v = Vec::new();
    for part in s.split(',') {
        if part.trim().is_empty() {
            return Err(format!("'{s}': an empty entry in the node list"));
        }
        match part.split_once('-') {
            Some((a, b)) if !a.trim().is_empty() => {
                let (a, b) = (id(a)?, id(b)?);
                if a > b {
                    return Err(format!("'{}': the range runs backwards", part.trim()));
                }
                v.extend(a..=b);
            }
            _ => v.push(id(part)?),
        }
    }
    v.sort_unstable();
    v.dedup();
    Ok(v)
}

/// One object as read: its value, or why it could not be.
pub type Read<T> = Result<T, String>;

/// What one node answered.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Found {
    /// Node id.
    pub node: u8,
    /// 0x1000 device type.
    pub device_type: Read<u32>,
    /// 0x1018:01..=04: vendor id, product code, revision number, serial number.
    pub identity: [Read<u32>; 4],
    /// 0x1008 manufacturer device name.
    pub name: Read<String>,
}

impl Found {
    /// The device profile: the low 16 bits of the device type (402: a CiA 402 drive).
    pub fn profile(&self) -> Option<u16> {
        self.device_type.as_ref().ok().map(|d| (*d & 0xFFFF) as u16)
    }

    /// The identity values that were read.
    pub fn identity_values(&self) -> [Option<u32>; 4] {
        let mut out = [None; 4];
        for (o, r) in out.iter_mut().zip(&self.identity) {
            *o = r.as_ref().ok().copied();
        }
        out
    }
}

/// Where a node's probe stands.
#[derive(Debug, Clone)]
struct Probe {
    /// Index into [`READS`] of the read running.
    step: usize,
    raw: Vec<Read<Vec<u8>>>,
}

/// The scan of a list of nodes, as a sans-IO peer.
#[derive(Debug)]
pub struct Scan {
    client: SdoClient,
    timeout_ms: u32,
    waiting: VecDeque<u8>,
    running: BTreeMap<u8, Probe>,
    found: Vec<Found>,
    /// A request the transmit queue refused: the scan cannot be trusted.
    send_failure: Option<String>,
}

impl Scan {
    /// A scan of `nodes`, waiting `timeout_ms` for each answer.
    pub fn new(nodes: &[u8], timeout_ms: u32) -> Self {
        Self {
            client: SdoClient::with_config(ClientConfig {
                timeout: Micros::from(timeout_ms) * 1000,
                ..ClientConfig::default()
            }),
            timeout_ms,
            waiting: nodes.iter().copied().collect(),
            running: BTreeMap::new(),
            found: Vec::new(),
            send_failure: None,
        }
    }

    /// Sends the first requests.
    pub fn start(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.fill(now, out);
    }

    /// The nodes that answered, by node id; `Err` when a request could not be sent.
    pub fn into_result(mut self) -> Result<Vec<Found>, String> {
        if let Some(e) = self.send_failure {
            return Err(e);
        }
        self.found.sort_by_key(|f| f.node);
        Ok(self.found)
    }

    fn fill(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        while self.running.len() < IN_FLIGHT {
            let Some(node) = self.waiting.pop_front() else {
                break;
            };
            self.running.insert(
                node,
                Probe {
                    step: 0,
                    raw: Vec::new(),
                },
            );
            self.request(node, now, out);
        }
    }

    /// Starts the read the probe of `node` is at.
    fn request(&mut self, node: u8, now: Monotonic, out: &mut Vec<CanFrame>) {
        let step = self.running[&node].step;
        let (index, sub) = READS[step];
        match self.client.start_upload(node, index, sub, now) {
            Ok(f) => out.push(f),
            // Only an invalid node id or a busy client refuse; neither happens here, but an
            // answer is recorded so that the probe still ends.
            Err(e) => self.record(node, Err(e), now, out),
        }
    }

    fn record(
        &mut self,
        node: u8,
        r: Result<Vec<u8>, SdoError>,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) {
        let timeout_ms = self.timeout_ms;
        let Some(p) = self.running.get_mut(&node) else {
            return;
        };
        if p.step == 0 && matches!(r, Err(SdoError::Timeout { .. })) {
            // No answer to 0x1000: nobody at this node id.
            self.running.remove(&node);
            return;
        }
        p.raw.push(r.map_err(|e| describe(&e, timeout_ms)));
        p.step += 1;
        if p.step < READS.len() {
            self.request(node, now, out);
        } else if let Some(p) = self.running.remove(&node) {
            self.found.push(decode(node, p.raw));
        }
    }

    fn step(&mut self, step: ClientStep, now: Monotonic, out: &mut Vec<CanFrame>) {
        out.extend(step.frames);
        for c in step.completions {
            let r = c.result.map(|o| match o {
                Outcome::Upload(d) => d,
                Outcome::Download => Vec::new(),
            });
            self.record(c.node, r, now, out);
        }
        self.fill(now, out);
    }
}

/// An SDO failure as the table says it.
fn describe(e: &SdoError, timeout_ms: u32) -> String {
    match e {
        SdoError::Aborted { code, .. } => format!("not readable: {code}"),
        SdoError::Timeout { .. } => format!("no answer within {timeout_ms} ms"),
        other => other.to_string(),
    }
}

fn decode(node: u8, raw: Vec<Read<Vec<u8>>>) -> Found {
    let u32_of = |r: &Read<Vec<u8>>| -> Read<u32> {
        let d = r.as_ref().map_err(Clone::clone)?;
        match d.as_slice() {
            [a, b, c, e] => Ok(u32::from_le_bytes([*a, *b, *c, *e])),
            _ => Err(format!("{} bytes where UNSIGNED32 has 4", d.len())),
        }
    };
    let name = raw[5]
        .as_ref()
        .map(|d| {
            // VISIBLE_STRING: some devices pad with NULs.
            let end = d.iter().position(|b| *b == 0).unwrap_or(d.len());
            String::from_utf8_lossy(&d[..end]).into_owned()
        })
        .map_err(Clone::clone);
    Found {
        node,
        device_type: u32_of(&raw[0]),
        identity: [
            u32_of(&raw[1]),
            u32_of(&raw[2]),
            u32_of(&raw[3]),
            u32_of(&raw[4]),
        ],
        name,
    }
}

impl Peer for Scan {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        let step = self.client.handle(frame, now);
        self.step(step, now, out);
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let step = self.client.poll(now);
        self.step(step, now, out);
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.client.next_deadline()
    }
    fn bus_condition(&mut self, kind: &BusErrorKind, _now: Monotonic) {
        tracing::warn!("bus error: {kind}");
    }
    fn send_failed(&mut self, frame: &CanFrame, _now: Monotonic) {
        self.send_failure.get_or_insert_with(|| {
            format!(
                "sending {frame} failed: the transmit queue stayed full (bus saturated, or no \
                 other node acknowledging)"
            )
        });
    }
    fn finished(&self) -> bool {
        self.send_failure.is_some() || (self.waiting.is_empty() && self.running.is_empty())
    }
}

/// One configured joint against the bus.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct JointCheck {
    /// Joint number, 1-based.
    pub joint: usize,
    /// Its configured node id.
    pub node: u8,
    /// The node answered.
    pub found: bool,
    /// Each identity entry that differs from what the joint expects: "vendor id (0x1018:01):
    /// expected 0x…, found 0x…".
    pub mismatches: Vec<String>,
}

/// A scan compared with a config.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Check {
    /// Every configured joint, in order.
    pub joints: Vec<JointCheck>,
    /// Nodes that answered but no joint is configured at.
    pub unexpected: Vec<u8>,
}

impl Check {
    /// Why the bus is not the configured arm (empty: it is).
    pub fn problems(&self) -> Vec<String> {
        let mut v = Vec::new();
        for j in &self.joints {
            if !j.found {
                v.push(format!("joint {} (node {}): no answer", j.joint, j.node));
            }
            for m in &j.mismatches {
                v.push(format!("joint {} (node {}): {m}", j.joint, j.node));
            }
        }
        v
    }
}

/// Compares `found` with `cfg`; `expected[j]` is what joint j's drive must report
/// ([`expected_identities`]).
pub fn check(cfg: &Config, expected: &[ExpectedIdentity], found: &[Found]) -> Check {
    let joints = cfg
        .joints
        .iter()
        .zip(expected)
        .enumerate()
        .map(|(j, (joint, want))| {
            let f = found.iter().find(|f| f.node == joint.node_id);
            let mismatches = f
                .map(|f| {
                    want.mismatches(f.identity_values())
                        .into_iter()
                        .map(|(what, sub, w, got)| {
                            let got = match got {
                                Some(g) => format!("0x{g:08X}"),
                                None => "nothing readable".to_string(),
                            };
                            format!("{what} (0x1018:{sub:02X}): expected 0x{w:08X}, found {got}")
                        })
                        .collect()
                })
                .unwrap_or_default();
            JointCheck {
                joint: j + 1,
                node: joint.node_id,
                found: f.is_some(),
                mismatches,
            }
        })
        .collect();
    let unexpected = found
        .iter()
        .map(|f| f.node)
        .filter(|n| !cfg.joints.iter().any(|j| j.node_id == *n))
        .collect();
    Check { joints, unexpected }
}

/// What each joint of `cfg` expects its drive to report: with the joint's EDS where the config
/// names one (`[[joints]] eds` or `[drive] eds`), as the boot plan does; else urcan's drive.
pub fn expected_identities(cfg: &Config) -> Result<Vec<ExpectedIdentity>, CommandError> {
    (0..cfg.joints.len())
        .map(|j| {
            let named = cfg.joints[j].eds.is_some() || cfg.drive.eds.is_some();
            let eds: Option<std::borrow::Cow<'static, Eds>> = if named {
                Some(
                    crate::bridge::drive_profile::load_eds(cfg, j)
                        .map_err(|e| CommandError(e.to_string()))?,
                )
            } else {
                None
            };
            Ok(expected_identity(cfg, j, eds.as_deref()))
        })
        .collect()
}

/// The profile's name, for the table.
fn profile_name(p: u16) -> &'static str {
    match p {
        301 => "CiA 301 (generic)",
        401 => "CiA 401 (I/O)",
        402 => "CiA 402 (drive)",
        404 => "CiA 404 (measuring)",
        406 => "CiA 406 (encoder)",
        0 => "no profile",
        _ => "",
    }
}

fn hex(r: &Read<u32>) -> String {
    match r {
        Ok(v) => format!("0x{v:08X}"),
        Err(e) => e.clone(),
    }
}

/// The scan as a table (and, with a config, its comparison).
pub fn write_table(scanned: usize, found: &[Found], check: Option<&Check>) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{} of {scanned} node ids answered", found.len());
    for f in found {
        let joint = check
            .and_then(|c| c.joints.iter().find(|j| j.node == f.node))
            .map(|j| format!(" = joint {}", j.joint))
            .unwrap_or_else(|| {
                if check.is_some() {
                    " (not configured)".to_string()
                } else {
                    String::new()
                }
            });
        let _ = writeln!(s, "node {}{joint}", f.node);
        let profile = match f.profile() {
            Some(p) => format!(" profile {p} {}", profile_name(p)),
            None => String::new(),
        };
        let _ = writeln!(
            s,
            "  device type  {}{}",
            hex(&f.device_type),
            profile.trim_end()
        );
        for (what, r) in ["vendor id", "product code", "revision", "serial"]
            .iter()
            .zip(&f.identity)
        {
            let _ = writeln!(s, "  {what:<12} {}", hex(r));
        }
        let name = match &f.name {
            Ok(n) => format!("\"{n}\""),
            Err(e) => e.clone(),
        };
        let _ = writeln!(s, "  name         {name}");
    }
    if let Some(c) = check {
        for j in &c.joints {
            let state = if !j.found {
                "MISSING".to_string()
            } else if j.mismatches.is_empty() {
                "ok".to_string()
            } else {
                format!("MISMATCH: {}", j.mismatches.join("; "))
            };
            let _ = writeln!(s, "joint {} node {}: {state}", j.joint, j.node);
        }
        for n in &c.unexpected {
            let _ = writeln!(s, "node {n}: unexpected (no joint configured at it)");
        }
    }
    s
}

/// The scan as one JSON object: `{"scanned", "nodes": [...], "check"?: {...}}`.
pub fn to_json(scanned: usize, found: &[Found], check: Option<&Check>) -> String {
    #[derive(Serialize)]
    struct NodeJson<'a> {
        node: u8,
        device_type: Option<u32>,
        profile: Option<u16>,
        vendor_id: Option<u32>,
        product_code: Option<u32>,
        revision: Option<u32>,
        serial: Option<u32>,
        name: Option<&'a str>,
        /// Object → why it was not read.
        unreadable: BTreeMap<&'static str, &'a str>,
    }
    #[derive(Serialize)]
    struct Out<'a> {
        scanned: usize,
        nodes: Vec<NodeJson<'a>>,
        #[serde(skip_serializing_if = "Option::is_none")]
        check: Option<&'a Check>,
    }
    let nodes = found
        .iter()
        .map(|f| {
            let mut unreadable = BTreeMap::new();
            let objs = ["0x1000", "0x1018:01", "0x1018:02", "0x1018:03", "0x1018:04"];
            let reads = std::iter::once(&f.device_type).chain(&f.identity);
            for (o, r) in objs.iter().zip(reads) {
                if let Err(e) = r {
                    unreadable.insert(*o, e.as_str());
                }
            }
            if let Err(e) = &f.name {
                unreadable.insert("0x1008", e.as_str());
            }
            let id = f.identity_values();
            NodeJson {
                node: f.node,
                device_type: f.device_type.as_ref().ok().copied(),
                profile: f.profile(),
                vendor_id: id[0],
                product_code: id[1],
                revision: id[2],
                serial: id[3],
                name: f.name.as_deref().ok(),
                unreadable,
            }
        })
        .collect();
    serde_json::to_string(&Out {
        scanned,
        nodes,
        check,
    })
    .expect("serialisable")
}

/// Runs the scan of `nodes` on `bus` (the generic tokio driver, wall clock).
pub async fn scan(
    bus: &crate::bus::Bus,
    nodes: &[u8],
    timeout_ms: u32,
) -> Result<Vec<Found>, CommandError> {
    let mut s = Service(Scan::new(nodes, timeout_ms));
    let mut clock = crate::driver::Clock::wall();
    crate::driver::drive(&mut s, bus, &mut clock, std::future::pending(), None)
        .await
        .map_err(CommandError::msg)?;
    s.0.into_result().map_err(CommandError)
}

/// The scan as a service of the tokio driver.
struct Service(Scan);

impl Peer for Service {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.0.handle_into(frame, now, out)
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.0.poll_into(now, out)
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.0.next_deadline()
    }
    fn bus_condition(&mut self, kind: &BusErrorKind, now: Monotonic) {
        self.0.bus_condition(kind, now)
    }
    fn send_failed(&mut self, frame: &CanFrame, now: Monotonic) {
        self.0.send_failed(frame, now)
    }
    fn finished(&self) -> bool {
        self.0.finished()
    }
}

impl crate::driver::Service for Service {
    type Input = std::convert::Infallible;
    fn start(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.0.start(now, out)
    }
    /// Ctrl-C ends the process; the scan has no stop of its own (every probe times out).
    fn stop(&mut self, _now: Monotonic, _out: &mut Vec<CanFrame>) {}
}

/// `urcan scan`: scans `nodes` on `bus`, prints the table (or JSON) to `out`; with `cfg`,
/// compares and fails (after printing) when a joint is missing or not the expected drive.
pub async fn run(
    bus: &crate::bus::Bus,
    nodes: &[u8],
    timeout_ms: u32,
    cfg: Option<&Config>,
    json: bool,
    out: &mut dyn std::io::Write,
) -> Result<(), CommandError> {
    let expected = cfg.map(expected_identities).transpose()?;
    let found = scan(bus, nodes, timeout_ms).await?;
    let check = cfg
        .zip(expected.as_deref())
        .map(|(c, e)| check(c, e, &found));
    if json {
        writeln!(out, "{}", to_json(nodes.len(), &found, check.as_ref()))?;
    } else {
        write!(out, "{}", write_table(nodes.len(), &found, check.as_ref()))?;
    }
    match check.map(|c| c.problems()) {
        Some(p) if !p.is_empty() => Err(CommandError(format!(
            "the bus is not the configured arm: {}",
            p.join("; ")
        ))),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopen::sdo::AbortCode;

    #[test]
    fn node_lists_and_ranges_parse_and_bad_ones_are_named() {
        assert_eq!(parse_nodes("1-127").unwrap().len(), 127);
        assert_eq!(parse_nodes("5,1-3, 3").unwrap(), vec![1, 2, 3, 5]);
        assert_eq!(parse_nodes("42").unwrap(), vec![42]);
        assert!(parse_nodes("0").unwrap_err().contains("1..=127"));
        assert!(parse_nodes("1-128").unwrap_err().contains("node 128"));
        assert!(parse_nodes("9-3").unwrap_err().contains("backwards"));
        assert!(parse_nodes("1,,2").unwrap_err().contains("empty entry"));
        assert!(parse_nodes("a").unwrap_err().contains("'a'"));
        assert!(parse_nodes("-5").unwrap_err().contains("node -5"));
    }

    /// A server answering expedited uploads from a table, aborting the rest.
    fn answer(frame: &CanFrame, objects: &BTreeMap<(u8, u16, u8), Vec<u8>>) -> Option<CanFrame> {
        let id = frame.id();
        if !(0x601..=0x67F).contains(&id) {
            return None;
        }
        let node = (id - 0x600) as u8;
        let d = frame.data();
        let (index, sub) = (u16::from_le_bytes([d[1], d[2]]), d[3]);
        // Only nodes with at least one object answer at all.
        if !objects.keys().any(|(n, _, _)| *n == node) {
            return None;
        }
        let mut r = [0u8; 8];
        r[1..4].copy_from_slice(&d[1..4]);
        match objects.get(&(node, index, sub)) {
            Some(v) if v.len() <= 4 => {
                r[0] = 0x43 | (((4 - v.len()) as u8) << 2);
                r[4..4 + v.len()].copy_from_slice(v);
            }
            _ => {
                r[0] = 0x80;
                r[4..].copy_from_slice(&AbortCode::ObjectDoesNotExist.as_u32().to_le_bytes());
            }
        }
        Some(CanFrame::new(0x580 + u16::from(node), &r).unwrap())
    }

    /// Runs a scan against `objects` with an ideal bus: every request answered at once, time
    /// jumping to the next deadline when nothing is in flight.
    fn run_pure(nodes: &[u8], objects: &BTreeMap<(u8, u16, u8), Vec<u8>>) -> Vec<Found> {
        let mut s = Scan::new(nodes, 100);
        let mut now = Monotonic::ZERO;
        let mut out = Vec::new();
        s.start(now, &mut out);
        let mut rounds = 0;
        while !s.finished() {
            rounds += 1;
            assert!(rounds < 10_000, "the scan does not end");
            let sent = std::mem::take(&mut out);
            assert!(s.running.len() <= IN_FLIGHT);
            let replies: Vec<CanFrame> = sent.iter().filter_map(|f| answer(f, objects)).collect();
            for r in &replies {
                s.handle_into(r, now, &mut out);
            }
            if out.is_empty() {
                now = s.next_deadline().expect("a probe is waiting");
                s.poll_into(now, &mut out);
            }
        }
        s.into_result().unwrap()
    }

    #[test]
    fn absent_nodes_are_left_out_and_refused_objects_are_not_readable() {
        let mut objects = BTreeMap::new();
        objects.insert((3, 0x1000, 0), 0x0002_0192u32.to_le_bytes().to_vec());
        objects.insert((3, 0x1018, 1), 0x0055_5243u32.to_le_bytes().to_vec());
        objects.insert((3, 0x1018, 2), 0x402u32.to_le_bytes().to_vec());
        objects.insert((3, 0x1008, 0), b"abc".to_vec());
        // Node 90 refuses even 0x1000: it answered, so it is there.
        objects.insert((90, 0x2000, 0), vec![1]);
        let found = run_pure(&parse_nodes("1-127").unwrap(), &objects);
        assert_eq!(
            found.iter().map(|f| f.node).collect::<Vec<_>>(),
            vec![3, 90]
        );
        let f = &found[0];
        assert_eq!(f.device_type, Ok(0x0002_0192));
        assert_eq!(f.profile(), Some(402));
        assert_eq!(
            f.identity_values(),
            [Some(0x0055_5243), Some(0x402), None, None]
        );
        assert!(f.identity[2]
            .as_ref()
            .unwrap_err()
            .starts_with("not readable: "));
        assert_eq!(f.name, Ok("abc".to_string()));
        assert_eq!(found[1].profile(), None);
        assert!(found[1]
            .name
            .as_ref()
            .unwrap_err()
            .starts_with("not readable"));
    }

    fn found(node: u8, vendor: u32, product: u32) -> Found {
        Found {
            node,
            device_type: Ok(0x0002_0192),
            identity: [
                Ok(vendor),
                Ok(product),
                Err("not readable: x".into()),
                Ok(7),
            ],
            name: Ok("d".into()),
        }
    }

    #[test]
    fn the_check_names_missing_joints_mismatches_and_unexpected_nodes() {
        let cfg = Config::preset("ur5").unwrap();
        let expected = expected_identities(&cfg).unwrap();
        let nodes: Vec<u8> = cfg.joints.iter().map(|j| j.node_id).collect();
        let mut f: Vec<Found> = nodes[..5]
            .iter()
            .map(|n| found(*n, 0x0055_5243, 0x402))
            .collect();
        f[1].identity[0] = Ok(0x555);
        f.push(found(100, 1, 2));
        let c = check(&cfg, &expected, &f);
        assert_eq!(c.unexpected, vec![100]);
        assert!(c.joints[0].found && c.joints[0].mismatches.is_empty());
        assert_eq!(
            c.joints[1].mismatches,
            vec!["vendor id (0x1018:01): expected 0x00555243, found 0x00000555".to_string()]
        );
        assert!(!c.joints[5].found);
        let p = c.problems();
        assert_eq!(p.len(), 2, "{p:?}");
        assert!(p[1].contains("joint 6") && p[1].contains("no answer"));
        let table = write_table(127, &f, Some(&c));
        assert!(table.contains("joint 6 node 6: MISSING"), "{table}");
        assert!(table.contains("node 100: unexpected"), "{table}");
        assert!(table.contains("profile 402 CiA 402 (drive)"), "{table}");
        let json: serde_json::Value = serde_json::from_str(&to_json(127, &f, Some(&c))).unwrap();
        assert_eq!(json["nodes"][0]["profile"], 402);
        assert_eq!(
            json["nodes"][0]["unreadable"]["0x1018:03"],
            "not readable: x"
        );
        assert_eq!(json["check"]["unexpected"][0], 100);
        // Everything there and right: no problem.
        let ok: Vec<Found> = nodes
            .iter()
            .map(|n| found(*n, 0x0055_5243, 0x402))
            .collect();
        assert!(check(&cfg, &expected, &ok).problems().is_empty());
    }
}
