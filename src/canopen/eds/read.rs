//! Sections into an [`Eds`]: which section is what, the keys of each, and the checks that
//! tie them together (lists ↔ object sections, SubNumber ↔ sub sections, CompactSubObj ↔ its
//! name and value sections).

use std::collections::BTreeMap;

use super::ini::{Pair, Section};
use super::number;
use super::{
    AccessType, Commissioning, DeviceInfo, Eds, EdsError, EdsObject, EdsVar, FileInfo, ObjectType,
};

/// What a section name says the section is.
enum Kind {
    Object(u16),
    Sub(u16, u8),
    Names(u16),
    Values(u16),
    Links(u16),
    Named,
}

fn classify(name: &str) -> Result<Kind, String> {
    let b = name.as_bytes();
    if b.len() < 4 || !b[..4].iter().all(u8::is_ascii_hexdigit) {
        return Ok(Kind::Named);
    }
    let index = u16::from_str_radix(&name[..4], 16).map_err(|e| e.to_string())?;
    let rest = &name[4..];
    let lower = rest.to_ascii_lowercase();
    if rest.is_empty() {
        return Ok(Kind::Object(index));
    }
    if let Some(s) = lower.strip_prefix("sub") {
        if (1..=2).contains(&s.len()) && s.bytes().all(|c| c.is_ascii_hexdigit()) {
            let sub = u8::from_str_radix(s, 16).map_err(|e| e.to_string())?;
            return Ok(Kind::Sub(index, sub));
        }
        return Err(format!(
            "[{name}]: a sub-index section is [XXXXsubY] with Y one or two hex digits"
        ));
    }
    match lower.as_str() {
        "name" => Ok(Kind::Names(index)),
        "value" => Ok(Kind::Values(index)),
        "objectlinks" => Ok(Kind::Links(index)),
        // Four hex-looking letters that begin a word ("Face…", "Bead…") are a named section.
        _ if b[4].is_ascii_alphabetic() && !name[..4].bytes().all(|c| c.is_ascii_digit()) => {
            Ok(Kind::Named)
        }
        _ => Err(format!(
            "[{name}] is not an object section ([XXXX], [XXXXsubY], [XXXXName], [XXXXValue], [XXXXObjectLinks])"
        )),
    }
}

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, line: usize, message: impl Into<String>) -> EdsError {
        EdsError {
            file: self.file.to_string(),
            line,
            message: message.into(),
        }
    }

    fn int(&self, p: &Pair, sec: &Section, max: u128) -> Result<u128, EdsError> {
        match number::integer(&p.value, 0) {
            Ok(v) if v >= 0 && (v as u128) <= max => Ok(v as u128),
            Ok(v) => Err(self.err(
                p.line,
                format!("[{}] {}={v}: out of range 0..={max}", sec.name, p.key),
            )),
            Err(e) => Err(self.err(p.line, format!("[{}] {}: {e}", sec.name, p.key))),
        }
    }

    /// An optional integer: an empty value (`VendorNumber=`, as editors leave it) is none.
    fn opt_int(&self, p: &Pair, sec: &Section, max: u128) -> Result<Option<u128>, EdsError> {
        if p.value.trim().is_empty() {
            Ok(None)
        } else {
            self.int(p, sec, max).map(Some)
        }
    }

    fn flag(&self, p: &Pair, sec: &Section) -> Result<bool, EdsError> {
        match p.value.trim().to_ascii_lowercase().as_str() {
            "1" | "0x1" | "0x01" | "true" => Ok(true),
            "0" | "0x0" | "0x00" | "false" => Ok(false),
            v => Err(self.err(
                p.line,
                format!("[{}] {}={v}: expected 0 or 1", sec.name, p.key),
            )),
        }
    }
}

/// "1.0", "2.13": decimal numbers joined by single dots, as editors write a file's version.
fn dotted_version(v: &str) -> bool {
    let v = v.trim();
    v.contains('.')
        && v.split('.')
            .all(|p| !p.is_empty() && p.len() <= 3 && p.bytes().all(|b| b.is_ascii_digit()))
}

/// The value-carrying keys of an entry section, with their lines for the value checks.
#[derive(Default)]
struct VarKeys<'a> {
    name: Option<&'a Pair>,
    object_type: Option<&'a Pair>,
    data_type: Option<&'a Pair>,
    access: Option<&'a Pair>,
    default: Option<&'a Pair>,
    parameter_value: Option<&'a Pair>,
    low: Option<&'a Pair>,
    high: Option<&'a Pair>,
    pdo: Option<&'a Pair>,
    flags: Option<&'a Pair>,
    sub_number: Option<&'a Pair>,
    compact: Option<&'a Pair>,
    extra: Vec<(String, String)>,
}

fn keys(sec: &Section) -> VarKeys<'_> {
    let mut k = VarKeys::default();
    for p in &sec.pairs {
        let slot = match p.key.to_ascii_lowercase().as_str() {
            "parametername" => &mut k.name,
            "objecttype" => &mut k.object_type,
            "datatype" => &mut k.data_type,
            "accesstype" => &mut k.access,
            "defaultvalue" => &mut k.default,
            "parametervalue" => &mut k.parameter_value,
            "lowlimit" => &mut k.low,
            "highlimit" => &mut k.high,
            "pdomapping" => &mut k.pdo,
            "objflags" => &mut k.flags,
            "subnumber" => &mut k.sub_number,
            "compactsubobj" => &mut k.compact,
            _ => {
                k.extra.push((p.key.clone(), p.value.clone()));
                continue;
            }
        };
        *slot = Some(p);
    }
    k
}

impl Ctx<'_> {
    /// An entry from its keys. `fallback_type` is the DataType when the section has none
    /// (a DOMAIN object's is 0x000F).
    fn var(
        &self,
        sec: &Section,
        k: &VarKeys<'_>,
        fallback_type: Option<u16>,
    ) -> Result<EdsVar, EdsError> {
        fn need<'p>(
            cx: &Ctx<'_>,
            sec: &Section,
            p: Option<&'p Pair>,
            key: &str,
        ) -> Result<&'p Pair, EdsError> {
            p.ok_or_else(|| cx.err(sec.line, format!("[{}] has no {key}", sec.name)))
        }
        let name = need(self, sec, k.name, "ParameterName")?.value.clone();
        let data_type = match (k.data_type, fallback_type) {
            (Some(p), _) => self.int(p, sec, 0xFFFF)? as u16,
            (None, Some(t)) => t,
            (None, None) => need(self, sec, None, "DataType").map(|_| 0)?,
        };
        let ap = need(self, sec, k.access, "AccessType")?;
        let access = AccessType::parse(&ap.value).ok_or_else(|| {
            self.err(
                ap.line,
                format!(
                    "[{}] AccessType={}: expected ro, wo, rw, rwr, rww or const",
                    sec.name, ap.value
                ),
            )
        })?;
        let pdo_mapping = match k.pdo {
            Some(p) => self.flag(p, sec)?,
            None => false,
        };
        let obj_flags = match k.flags {
            Some(p) => self.int(p, sec, u128::from(u32::MAX))? as u32,
            None => 0,
        };
        let text = |p: Option<&Pair>| -> Result<Option<String>, EdsError> {
            let Some(p) = p else { return Ok(None) };
            number::check(data_type, &p.value, 1).map_err(|e| {
                self.err(
                    p.line,
                    format!(
                        "[{}] {}: {e} ({})",
                        sec.name,
                        p.key,
                        number::kind(data_type).1
                    ),
                )
            })?;
            Ok(Some(p.value.clone()))
        };
        Ok(EdsVar {
            name,
            data_type,
            access,
            pdo_mapping,
            default: text(k.default)?,
            parameter_value: text(k.parameter_value)?,
            low_limit: text(k.low)?,
            high_limit: text(k.high)?,
            obj_flags,
            extra: k.extra.clone(),
            line: sec.line,
        })
    }

    fn object_type(&self, sec: &Section, k: &VarKeys<'_>) -> Result<ObjectType, EdsError> {
        match k.object_type {
            None => Ok(ObjectType::Var),
            Some(p) => {
                let c = self.int(p, sec, 0xFF)?;
                ObjectType::from_code(c as u32).ok_or_else(|| {
                    self.err(
                        p.line,
                        format!(
                            "[{}] ObjectType={}: expected 0x0, 0x2, 0x5, 0x6, 0x7, 0x8 or 0x9",
                            sec.name, p.value
                        ),
                    )
                })
            }
        }
    }

    /// An object list: its entries by position. The entries are what counts: a
    /// SupportedObjects that disagrees with them (python-canopen's example drive says 105 and
    /// lists 104) is a warning, not a refusal; a position twice or not a number is an error.
    fn list(
        &self,
        sec: &Section,
        warnings: &mut Vec<EdsError>,
    ) -> Result<Vec<(u16, usize)>, EdsError> {
        let count = sec
            .get("SupportedObjects")
            .ok_or_else(|| self.err(sec.line, format!("[{}] has no SupportedObjects", sec.name)))?;
        let n = self.int(count, sec, 0xFFFF)? as usize;
        let mut by_pos: BTreeMap<usize, (u16, usize)> = BTreeMap::new();
        for p in &sec.pairs {
            if p.key.eq_ignore_ascii_case("SupportedObjects") {
                continue;
            }
            let pos: usize = p.key.parse().ok().filter(|x| *x > 0).ok_or_else(|| {
                self.err(
                    p.line,
                    format!("[{}] key {}: expected a position 1, 2, …", sec.name, p.key),
                )
            })?;
            let index = self.int(p, sec, 0xFFFF)? as u16;
            if let Some((_, first)) = by_pos.insert(pos, (index, p.line)) {
                return Err(self.err(
                    p.line,
                    format!(
                        "[{}] position {pos} twice (first at line {first})",
                        sec.name
                    ),
                ));
            }
        }
        let last = by_pos.keys().next_back().copied().unwrap_or(0);
        if by_pos.len() != n || last != n {
            warnings.push(self.err(
                count.line,
                format!(
                    "[{}] SupportedObjects={n} but {} entries follow (positions up to {last}); the entries are used",
                    sec.name,
                    by_pos.len()
                ),
            ));
        }
        Ok(by_pos.into_values().collect())
    }

    fn device_info(&self, sec: &Section) -> Result<DeviceInfo, EdsError> {
        let mut d = DeviceInfo::default();
        let mut rates: BTreeMap<u32, bool> = BTreeMap::new();
        for p in &sec.pairs {
            let key = p.key.to_ascii_lowercase();
            let u32max = u128::from(u32::MAX);
            match key.as_str() {
                "vendorname" => d.vendor_name = Some(p.value.clone()),
                "vendornumber" => d.vendor_number = self.opt_int(p, sec, u32max)?.map(|v| v as u32),
                "productname" => d.product_name = Some(p.value.clone()),
                "productnumber" => {
                    d.product_number = self.opt_int(p, sec, u32max)?.map(|v| v as u32)
                }
                "revisionnumber" => {
                    d.revision_number = self.opt_int(p, sec, u32max)?.map(|v| v as u32)
                }
                "ordercode" => d.order_code = Some(p.value.clone()),
                "simplebootupslave" => d.simple_boot_up_slave = self.flag(p, sec)?,
                "simplebootupmaster" => d.simple_boot_up_master = self.flag(p, sec)?,
                "granularity" => d.granularity = self.opt_int(p, sec, 64)?.unwrap_or(0) as u8,
                "dynamicchannelssupported" => {
                    d.dynamic_channels_supported = self.opt_int(p, sec, 0xFF)?.unwrap_or(0) as u8
                }
                "nrofrxpdo" => d.nr_of_rx_pdo = self.opt_int(p, sec, 512)?.unwrap_or(0) as u16,
                "nroftxpdo" => d.nr_of_tx_pdo = self.opt_int(p, sec, 512)?.unwrap_or(0) as u16,
                "lss_supported" => d.lss_supported = self.flag(p, sec)?,
                _ => match key.strip_prefix("baudrate_") {
                    Some(r) => {
                        let kbps: u32 = r.parse().map_err(|_| {
                            self.err(
                                p.line,
                                format!("[DeviceInfo] {}: expected BaudRate_<kbit/s>", p.key),
                            )
                        })?;
                        rates.insert(kbps, self.flag(p, sec)?);
                    }
                    None => d.extra.push((p.key.clone(), p.value.clone())),
                },
            }
        }
        for (r, on) in rates {
            if on {
                d.baud_rates.push(r);
            } else {
                d.baud_rates_unsupported.push(r);
            }
        }
        Ok(d)
    }

    fn commissioning(&self, sec: &Section) -> Result<Commissioning, EdsError> {
        let mut c = Commissioning::default();
        for p in &sec.pairs {
            match p.key.to_ascii_lowercase().as_str() {
                "nodeid" => {
                    let n = self.int(p, sec, 127)? as u8;
                    if n == 0 {
                        return Err(self.err(p.line, "[DeviceComissioning] NodeID=0: 1..=127"));
                    }
                    c.node_id = Some(n);
                }
                "nodename" => c.node_name = Some(p.value.clone()),
                "baudrate" => c.baudrate = Some(self.int(p, sec, 1_000_000)? as u32),
                "netnumber" => c.net_number = Some(self.int(p, sec, u128::from(u32::MAX))? as u32),
                "networkname" => c.network_name = Some(p.value.clone()),
                "canopenmanager" => c.canopen_manager = Some(self.flag(p, sec)?),
                "lss_serialnumber" => {
                    c.lss_serial_number = Some(self.int(p, sec, u128::from(u32::MAX))? as u32)
                }
                _ => c.extra.push((p.key.clone(), p.value.clone())),
            }
        }
        Ok(c)
    }

    /// `[XXXXName]` / `[XXXXValue]`: NrOfEntries and `sub=text` pairs (sub in decimal).
    fn sub_texts(
        &self,
        sec: &Section,
        compact: u8,
    ) -> Result<BTreeMap<u8, (String, usize)>, EdsError> {
        let count = sec
            .get("NrOfEntries")
            .ok_or_else(|| self.err(sec.line, format!("[{}] has no NrOfEntries", sec.name)))?;
        let n = self.int(count, sec, 0xFE)? as usize;
        let mut out = BTreeMap::new();
        for p in &sec.pairs {
            if p.key.eq_ignore_ascii_case("NrOfEntries") {
                continue;
            }
            let sub = p
                .key
                .parse::<u8>()
                .ok()
                .filter(|s| (1..=compact).contains(s))
                .ok_or_else(|| {
                    self.err(
                        p.line,
                        format!(
                            "[{}] key {}: expected a sub-index 1..={compact} (CompactSubObj)",
                            sec.name, p.key
                        ),
                    )
                })?;
            out.insert(sub, (p.value.clone(), p.line));
        }
        if out.len() != n {
            return Err(self.err(
                count.line,
                format!(
                    "[{}] NrOfEntries={n} but {} entries follow",
                    sec.name,
                    out.len()
                ),
            ));
        }
        Ok(out)
    }
}

/// The keys of an ARRAY/RECORD/NULL header that describe no value of its own, kept as
/// written (`null`: SubNumber too, which a NULL object has no use for).
fn leftover(k: &VarKeys<'_>, null: bool) -> Vec<(String, String)> {
    let mut extra = k.extra.clone();
    let known = [
        k.data_type,
        k.access,
        k.default,
        k.parameter_value,
        k.low,
        k.high,
        k.pdo,
        k.compact,
        if null { k.sub_number } else { None },
    ];
    extra.extend(
        known
            .into_iter()
            .flatten()
            .map(|p| (p.key.clone(), p.value.clone())),
    );
    extra
}

/// Sub 0 of a CompactSubObj array: the number of entries, UNSIGNED8, read only.
pub(super) fn compact_count(n: u8, line: usize) -> EdsVar {
    EdsVar {
        name: "Number of entries".into(),
        data_type: 0x0005,
        access: AccessType::Ro,
        pdo_mapping: false,
        default: Some(n.to_string()),
        parameter_value: None,
        low_limit: None,
        high_limit: None,
        obj_flags: 0,
        extra: Vec::new(),
        line,
    }
}

/// The name a CompactSubObj sub-entry gets when `[XXXXName]` does not name it.
pub(super) fn compact_name(object: &str, sub: u8) -> String {
    format!("{object}{sub}")
}

/// Builds the [`Eds`] from its sections.
pub(super) fn eds(sections: Vec<Section>, file: &str) -> Result<Eds, EdsError> {
    let cx = Ctx { file };
    let mut file_info = None;
    let mut device_info = None;
    let mut dummy_usage = BTreeMap::new();
    let mut commissioning = None;
    let mut lists: [Option<Vec<(u16, usize)>>; 3] = [None, None, None];
    let mut objects: BTreeMap<u16, EdsObject> = BTreeMap::new();
    let mut subs: Vec<(u16, u8, &Section)> = Vec::new();
    let mut names: Vec<(u16, &Section)> = Vec::new();
    let mut values: Vec<(u16, &Section)> = Vec::new();
    let mut links: Vec<(u16, &Section)> = Vec::new();
    let mut other_sections = Vec::new();
    let mut warnings = Vec::new();

    for sec in &sections {
        match classify(&sec.name).map_err(|e| cx.err(sec.line, e))? {
            Kind::Named => match sec.name.to_ascii_lowercase().as_str() {
                "fileinfo" => {
                    let mut fi = FileInfo::default();
                    for p in &sec.pairs {
                        let k = p.key.to_ascii_lowercase();
                        if k == "fileversion" || k == "filerevision" {
                            // CiA 306 wants an Unsigned8; drive makers' tools write "1.0".
                            // A dotted version numbers the file, says nothing of the drive,
                            // and is kept as written with a warning; anything else is refused.
                            if let Err(e) = cx.opt_int(p, sec, 0xFF) {
                                if !dotted_version(&p.value) {
                                    return Err(e);
                                }
                                warnings.push(cx.err(
                                    p.line,
                                    format!(
                                        "[FileInfo] {}={}: a dotted version, not the Unsigned8 \
                                         CiA 306 asks for; kept as written",
                                        p.key,
                                        p.value.trim()
                                    ),
                                ));
                            }
                        }
                        fi.pairs.push((p.key.clone(), p.value.clone()));
                    }
                    file_info = Some(fi);
                }
                "deviceinfo" => device_info = Some(cx.device_info(sec)?),
                "dummyusage" => {
                    for p in &sec.pairs {
                        let idx = p
                            .key
                            .to_ascii_lowercase()
                            .strip_prefix("dummy")
                            .and_then(|h| u16::from_str_radix(h, 16).ok())
                            .filter(|i| (1..=0x1F).contains(i))
                            .ok_or_else(|| {
                                cx.err(
                                    p.line,
                                    format!(
                                        "[DummyUsage] key {}: expected DummyXXXX (a data type index)",
                                        p.key
                                    ),
                                )
                            })?;
                        dummy_usage.insert(idx, cx.flag(p, sec)?);
                    }
                }
                "devicecomissioning" | "devicecommissioning" => {
                    commissioning = Some(cx.commissioning(sec)?)
                }
                "mandatoryobjects" => lists[0] = Some(cx.list(sec, &mut warnings)?),
                "optionalobjects" => lists[1] = Some(cx.list(sec, &mut warnings)?),
                "manufacturerobjects" => lists[2] = Some(cx.list(sec, &mut warnings)?),
                _ => other_sections.push(sec.clone()),
            },
            Kind::Object(index) => {
                let k = keys(sec);
                let object_type = cx.object_type(sec, &k)?;
                let name = k
                    .name
                    .ok_or_else(|| {
                        cx.err(sec.line, format!("[{}] has no ParameterName", sec.name))
                    })?
                    .value
                    .clone();
                let obj_flags = match k.flags {
                    Some(p) => cx.int(p, sec, u128::from(u32::MAX))? as u32,
                    None => 0,
                };
                let mut o = EdsObject {
                    index,
                    name,
                    object_type,
                    sub_number: None,
                    compact_sub_obj: None,
                    obj_flags,
                    var: None,
                    subs: BTreeMap::new(),
                    links: Vec::new(),
                    extra: Vec::new(),
                    line: sec.line,
                };
                let compact = match k.compact {
                    Some(p) => Some((p, cx.int(p, sec, 0xFE)? as u8)),
                    None => None,
                }
                .filter(|(_, n)| *n > 0);
                if let (true, Some((p, n))) = (object_type.has_subs(), compact) {
                    // CompactSubObj=N, N ≥ 1: subs 1..=N share the object's description.
                    if object_type != ObjectType::Array {
                        return Err(cx.err(
                            p.line,
                            format!("[{}] CompactSubObj is for ARRAY objects only", sec.name),
                        ));
                    }
                    if let Some(q) = k.sub_number {
                        return Err(cx.err(
                            q.line,
                            format!("[{}] has both SubNumber and CompactSubObj", sec.name),
                        ));
                    }
                    o.compact_sub_obj = Some(n);
                    let template = cx.var(sec, &k, None)?;
                    o.subs.insert(0, compact_count(n, sec.line));
                    for s in 1..=n {
                        let mut v = template.clone();
                        v.name = compact_name(&o.name, s);
                        v.extra.clear();
                        o.subs.insert(s, v);
                    }
                    o.extra = template.extra;
                } else if object_type.has_subs() {
                    let p = k.sub_number.ok_or_else(|| {
                        cx.err(
                            sec.line,
                            format!(
                                "[{}] ({:?}) has neither SubNumber nor CompactSubObj",
                                sec.name, object_type
                            ),
                        )
                    })?;
                    o.sub_number = Some(cx.int(p, sec, 0xFF)? as u8);
                    o.extra = leftover(&k, false);
                } else if object_type != ObjectType::Null {
                    if let Some(p) = k.sub_number.or(k.compact) {
                        return Err(cx.err(
                            p.line,
                            format!(
                                "[{}] {} on a {:?} object (only ARRAY, RECORD and DEFSTRUCT have sub-indices)",
                                sec.name, p.key, object_type
                            ),
                        ));
                    }
                    let fallback = (object_type == ObjectType::Domain).then_some(0x000F);
                    o.var = Some(cx.var(sec, &k, fallback)?);
                } else {
                    o.extra = leftover(&k, true);
                }
                objects.insert(index, o);
            }
            Kind::Sub(i, s) => subs.push((i, s, sec)),
            Kind::Names(i) => names.push((i, sec)),
            Kind::Values(i) => values.push((i, sec)),
            Kind::Links(i) => links.push((i, sec)),
        }
    }

    let need = |what: &str| cx.err(1, format!("no [{what}] section"));
    // CiA 306 requires [FileInfo], but generated files (ros2_canopen's test drives) leave it
    // out and it describes only the file: absent, it is empty.
    let file_info = file_info.unwrap_or_default();
    let device_info = device_info.ok_or_else(|| need("DeviceInfo"))?;

    // Sub sections into their objects.
    for (i, s, sec) in subs {
        let Some(o) = objects.get_mut(&i) else {
            return Err(cx.err(
                sec.line,
                format!("[{}] without its object section [{i:04X}]", sec.name),
            ));
        };
        if !o.object_type.has_subs() {
            return Err(cx.err(
                sec.line,
                format!(
                    "[{}]: [{i:04X}] is a {:?}, which has no sub-indices",
                    sec.name, o.object_type
                ),
            ));
        }
        if o.compact_sub_obj.is_some() {
            return Err(cx.err(
                sec.line,
                format!(
                    "[{}]: [{i:04X}] describes its subs with CompactSubObj",
                    sec.name
                ),
            ));
        }
        let k = keys(sec);
        if cx.object_type(sec, &k)? != ObjectType::Var {
            return Err(cx.err(
                sec.line,
                format!("[{}] ObjectType: a sub-index is a VAR (0x7)", sec.name),
            ));
        }
        if let Some(p) = k.sub_number.or(k.compact) {
            return Err(cx.err(p.line, format!("[{}] {} on a sub-index", sec.name, p.key)));
        }
        let v = cx.var(sec, &k, None)?;
        o.subs.insert(s, v);
    }
    for o in objects.values() {
        if let Some(n) = o.sub_number {
            if o.subs.len() > usize::from(n) {
                // The highest sub-index is the one beyond: SubNumber counts sub 0 too.
                let (s, v) = o.subs.iter().next_back().expect("more than n ≥ 0 subs");
                return Err(cx.err(
                    v.line,
                    format!(
                        "[{:04X}sub{s:X}]: sub-index 0x{s:02X} beyond SubNumber={n} of [{:04X}] (line {}), which has {} sub-index sections",
                        o.index,
                        o.index,
                        o.line,
                        o.subs.len()
                    ),
                ));
            }
            // Fewer sections than SubNumber declares: nothing is lost or guessed (the
            // sub-indices described are the object's, an absent one answers "no such
            // sub-index"), so the file is read with a warning at the object's line, as a
            // miscounted object list is. Published drive files do this (SCHUNK's DCF of the
            // PRBT's modules: [2060] SubNumber=4 without a sub 0).
            if o.subs.len() != usize::from(n) {
                let missing: Vec<String> = (0..=u8::MAX)
                    .filter(|s| !o.subs.contains_key(s))
                    .take(usize::from(n).saturating_sub(o.subs.len()).min(4))
                    .map(|s| format!("{s}"))
                    .collect();
                warnings.push(cx.err(
                    o.line,
                    format!(
                        "[{:04X}] SubNumber={n} but {} sub-index section(s) follow (none for \
                         sub {}{}); the sections given are used",
                        o.index,
                        o.subs.len(),
                        missing.join(", "),
                        if usize::from(n) - o.subs.len() > 4 {
                            ", …"
                        } else {
                            ""
                        }
                    ),
                ));
            }
        }
    }

    for (i, sec, is_name) in names
        .into_iter()
        .map(|(i, s)| (i, s, true))
        .chain(values.into_iter().map(|(i, s)| (i, s, false)))
    {
        let Some(n) = objects.get(&i).and_then(|o| o.compact_sub_obj) else {
            return Err(cx.err(
                sec.line,
                format!("[{}]: [{i:04X}] is not a CompactSubObj array", sec.name),
            ));
        };
        let texts = cx.sub_texts(sec, n)?;
        let o = objects.get_mut(&i).expect("checked above");
        for (s, (t, line)) in texts {
            let v = o.subs.get_mut(&s).expect("1..=n exist");
            if is_name {
                v.name = t;
            } else {
                number::check(v.data_type, &t, 1)
                    .map_err(|e| cx.err(line, format!("[{}] {s}: {e}", sec.name)))?;
                v.parameter_value = Some(t);
            }
        }
    }

    for (i, sec) in links {
        let count = sec
            .get("ObjectLinks")
            .ok_or_else(|| cx.err(sec.line, format!("[{}] has no ObjectLinks", sec.name)))?;
        let n = cx.int(count, sec, 0xFFFF)? as usize;
        let mut l = BTreeMap::new();
        for p in &sec.pairs {
            if p.key.eq_ignore_ascii_case("ObjectLinks") {
                continue;
            }
            let pos = p
                .key
                .parse::<usize>()
                .ok()
                .filter(|x| (1..=n).contains(x))
                .ok_or_else(|| {
                    cx.err(
                        p.line,
                        format!("[{}] key {}: expected a position 1..={n}", sec.name, p.key),
                    )
                })?;
            l.insert(pos, cx.int(p, sec, 0xFFFF)? as u16);
        }
        if l.len() != n {
            return Err(cx.err(
                count.line,
                format!(
                    "[{}] ObjectLinks={n} but {} links follow",
                    sec.name,
                    l.len()
                ),
            ));
        }
        let Some(o) = objects.get_mut(&i) else {
            return Err(cx.err(
                sec.line,
                format!("[{}] without its object section [{i:04X}]", sec.name),
            ));
        };
        o.links = l.into_values().collect();
    }

    // The lists and the object sections name the same objects, each once.
    let titles = ["MandatoryObjects", "OptionalObjects", "ManufacturerObjects"];
    let mut listed: BTreeMap<u16, (&str, usize)> = BTreeMap::new();
    let mut out_lists: [Vec<u16>; 3] = Default::default();
    for (k, l) in lists.iter().enumerate() {
        let Some(entries) = l else {
            if k == 0 {
                return Err(need("MandatoryObjects"));
            }
            continue;
        };
        for &(index, line) in entries {
            if let Some((t, first)) = listed.get(&index) {
                return Err(cx.err(
                    line,
                    format!("0x{index:04X} listed twice (first in [{t}] at line {first})"),
                ));
            }
            if !objects.contains_key(&index) {
                return Err(cx.err(
                    line,
                    format!(
                        "[{}] lists 0x{index:04X}, which has no [{index:04X}] section",
                        titles[k]
                    ),
                ));
            }
            listed.insert(index, (titles[k], line));
            out_lists[k].push(index);
        }
    }
    for o in objects.values() {
        if !listed.contains_key(&o.index) {
            return Err(cx.err(
                o.line,
                format!(
                    "[{:04X}] is in none of [MandatoryObjects], [OptionalObjects], [ManufacturerObjects]",
                    o.index
                ),
            ));
        }
    }
    let [mandatory, optional, manufacturer] = out_lists;
    Ok(Eds {
        file: file.to_string(),
        file_info,
        device_info,
        dummy_usage,
        commissioning,
        objects,
        mandatory,
        optional,
        manufacturer,
        other_sections,
        warnings,
    })
}
