//! An [`Eds`] back to CiA 306 text, and the DCF of a configured device.
//!
//! The layout is the one eds-utils' `eds-validate` and python-canopen read: one blank line
//! after each section, no blank line inside one, no comment lines (a comment block without a
//! section header is a block `eds-validate` rejects).

use std::fmt::Write as _;

use super::read::{compact_count, compact_name};
use super::{number, Commissioning, Eds, EdsObject, EdsVar};

/// The text of `eds`. [`super::parse`] of it gives `eds` back (but for line numbers).
pub fn write(eds: &Eds) -> String {
    let mut out = String::new();
    let mut sec = |out: &mut String, name: &str, pairs: &[(String, String)]| {
        let _ = writeln!(out, "[{name}]");
        for (k, v) in pairs {
            let _ = writeln!(out, "{k}={v}");
        }
        out.push('\n');
    };
    sec(&mut out, "FileInfo", &eds.file_info.pairs);

    let d = &eds.device_info;
    let mut p: Vec<(String, String)> = Vec::new();
    let put = |p: &mut Vec<(String, String)>, k: &str, v: String| p.push((k.into(), v));
    if let Some(v) = &d.vendor_name {
        put(&mut p, "VendorName", v.clone());
    }
    if let Some(v) = d.vendor_number {
        put(&mut p, "VendorNumber", format!("0x{v:08X}"));
    }
    if let Some(v) = &d.product_name {
        put(&mut p, "ProductName", v.clone());
    }
    if let Some(v) = d.product_number {
        put(&mut p, "ProductNumber", format!("0x{v:08X}"));
    }
    if let Some(v) = d.revision_number {
        put(&mut p, "RevisionNumber", format!("0x{v:08X}"));
    }
    if let Some(v) = &d.order_code {
        put(&mut p, "OrderCode", v.clone());
    }
    let mut rates: Vec<(u32, bool)> = d
        .baud_rates
        .iter()
        .map(|r| (*r, true))
        .chain(d.baud_rates_unsupported.iter().map(|r| (*r, false)))
        .collect();
    rates.sort_unstable();
    for (r, on) in rates {
        put(&mut p, &format!("BaudRate_{r}"), u8::from(on).to_string());
    }
    let flag = |b: bool| u8::from(b).to_string();
    put(&mut p, "SimpleBootUpMaster", flag(d.simple_boot_up_master));
    put(&mut p, "SimpleBootUpSlave", flag(d.simple_boot_up_slave));
    put(&mut p, "Granularity", d.granularity.to_string());
    put(
        &mut p,
        "DynamicChannelsSupported",
        d.dynamic_channels_supported.to_string(),
    );
    put(&mut p, "NrOfRXPDO", d.nr_of_rx_pdo.to_string());
    put(&mut p, "NrOfTXPDO", d.nr_of_tx_pdo.to_string());
    put(&mut p, "LSS_Supported", flag(d.lss_supported));
    p.extend(d.extra.iter().cloned());
    sec(&mut out, "DeviceInfo", &p);

    if let Some(c) = &eds.commissioning {
        sec(&mut out, "DeviceComissioning", &commissioning_pairs(c));
    }
    if !eds.dummy_usage.is_empty() {
        let p: Vec<_> = eds
            .dummy_usage
            .iter()
            .map(|(i, on)| (format!("Dummy{i:04X}"), flag(*on)))
            .collect();
        sec(&mut out, "DummyUsage", &p);
    }
    for (title, list) in [
        ("MandatoryObjects", &eds.mandatory),
        ("OptionalObjects", &eds.optional),
        ("ManufacturerObjects", &eds.manufacturer),
    ] {
        // [MandatoryObjects] is always there; an empty optional list is left out.
        if list.is_empty() && title != "MandatoryObjects" {
            continue;
        }
        let mut p = vec![("SupportedObjects".to_string(), list.len().to_string())];
        p.extend(
            list.iter()
                .enumerate()
                .map(|(k, i)| ((k + 1).to_string(), format!("0x{i:04X}"))),
        );
        sec(&mut out, title, &p);
    }
    for s in &eds.other_sections {
        let p: Vec<_> = s
            .pairs
            .iter()
            .map(|p| (p.key.clone(), p.value.clone()))
            .collect();
        sec(&mut out, &s.name, &p);
    }
    for o in eds.objects.values() {
        object(&mut out, o, &mut sec);
    }
    out
}

fn commissioning_pairs(c: &Commissioning) -> Vec<(String, String)> {
    let mut p = Vec::new();
    if let Some(v) = c.node_id {
        p.push(("NodeID".into(), v.to_string()));
    }
    if let Some(v) = &c.node_name {
        p.push(("NodeName".into(), v.clone()));
    }
    if let Some(v) = c.baudrate {
        p.push(("Baudrate".into(), v.to_string()));
    }
    if let Some(v) = c.net_number {
        p.push(("NetNumber".into(), v.to_string()));
    }
    if let Some(v) = &c.network_name {
        p.push(("NetworkName".into(), v.clone()));
    }
    if let Some(v) = c.canopen_manager {
        p.push(("CANopenManager".into(), u8::from(v).to_string()));
    }
    if let Some(v) = c.lss_serial_number {
        p.push(("LSS_SerialNumber".into(), v.to_string()));
    }
    p.extend(c.extra.iter().cloned());
    p
}

/// The keys of an entry, after ParameterName and ObjectType.
fn var_pairs(v: &EdsVar, p: &mut Vec<(String, String)>) {
    p.push(("DataType".into(), format!("0x{:04X}", v.data_type)));
    p.push(("AccessType".into(), v.access.as_str().into()));
    for (k, t) in [
        ("LowLimit", &v.low_limit),
        ("HighLimit", &v.high_limit),
        ("DefaultValue", &v.default),
        ("ParameterValue", &v.parameter_value),
    ] {
        if let Some(t) = t {
            p.push((k.into(), t.clone()));
        }
    }
    p.push(("PDOMapping".into(), u8::from(v.pdo_mapping).to_string()));
}

/// Whether a CompactSubObj array can still be written compactly: its subs differ only in
/// their names and the ParameterValues of subs 1..
fn compact_ok(o: &EdsObject, n: u8) -> bool {
    let Some(first) = o.subs.get(&1) else {
        return false;
    };
    let mut c0 = compact_count(n, 0);
    if let Some(s0) = o.subs.get(&0) {
        c0.line = s0.line;
    }
    let same = |v: &EdsVar| {
        let mut a = v.clone();
        let mut b = first.clone();
        (a.name, a.parameter_value, a.line) = (String::new(), None, 0);
        (b.name, b.parameter_value, b.line) = (String::new(), None, 0);
        a == b
    };
    o.subs.len() == usize::from(n) + 1
        && o.subs.get(&0) == Some(&c0)
        && (1..=n).all(|s| o.subs.get(&s).is_some_and(same))
}

type SecFn<'a> = dyn FnMut(&mut String, &str, &[(String, String)]) + 'a;

fn object(out: &mut String, o: &EdsObject, sec: &mut SecFn<'_>) {
    let name = format!("{:04X}", o.index);
    let mut p = vec![
        ("ParameterName".to_string(), o.name.clone()),
        (
            "ObjectType".to_string(),
            format!("0x{:X}", o.object_type.code()),
        ),
    ];
    if let Some(v) = &o.var {
        var_pairs(v, &mut p);
        if v.obj_flags != 0 {
            p.push(("ObjFlags".into(), format!("0x{:X}", v.obj_flags)));
        }
        p.extend(v.extra.iter().cloned());
        sec(out, &name, &p);
    } else if let Some(n) = o.compact_sub_obj.filter(|n| compact_ok(o, *n)) {
        let mut template = o.subs[&1].clone();
        template.parameter_value = None;
        var_pairs(&template, &mut p);
        p.push(("CompactSubObj".into(), n.to_string()));
        if o.obj_flags != 0 {
            p.push(("ObjFlags".into(), format!("0x{:X}", o.obj_flags)));
        }
        p.extend(o.extra.iter().cloned());
        sec(out, &name, &p);
        let named: Vec<_> = (1..=n)
            .filter(|s| o.subs[s].name != compact_name(&o.name, *s))
            .map(|s| (s.to_string(), o.subs[&s].name.clone()))
            .collect();
        let valued: Vec<_> = (1..=n)
            .filter_map(|s| {
                o.subs[&s]
                    .parameter_value
                    .clone()
                    .map(|v| (s.to_string(), v))
            })
            .collect();
        for (suffix, list) in [("Name", named), ("Value", valued)] {
            if list.is_empty() {
                continue;
            }
            let mut q = vec![("NrOfEntries".to_string(), list.len().to_string())];
            q.extend(list);
            sec(out, &format!("{name}{suffix}"), &q);
        }
    } else {
        if o.object_type.has_subs() {
            p.push(("SubNumber".into(), format!("0x{:X}", o.subs.len())));
        }
        if o.obj_flags != 0 {
            p.push(("ObjFlags".into(), format!("0x{:X}", o.obj_flags)));
        }
        p.extend(
            o.extra
                .iter()
                .filter(|(k, _)| !k.eq_ignore_ascii_case("CompactSubObj"))
                .cloned(),
        );
        sec(out, &name, &p);
        for (s, v) in &o.subs {
            let mut q = vec![
                ("ParameterName".to_string(), v.name.clone()),
                ("ObjectType".to_string(), "0x7".to_string()),
            ];
            var_pairs(v, &mut q);
            if v.obj_flags != 0 {
                q.push(("ObjFlags".into(), format!("0x{:X}", v.obj_flags)));
            }
            q.extend(v.extra.iter().cloned());
            sec(out, &format!("{name}sub{s:X}"), &q);
        }
    }
    if !o.links.is_empty() {
        let mut q = vec![("ObjectLinks".to_string(), o.links.len().to_string())];
        q.extend(
            o.links
                .iter()
                .enumerate()
                .map(|(k, i)| ((k + 1).to_string(), format!("0x{i:04X}"))),
        );
        sec(out, &format!("{name}ObjectLinks"), &q);
    }
}

/// The DCF of a device configured from `eds`: the EDS with a ParameterValue for each written
/// `(index, sub, little-endian bytes)` (the last write of an entry wins: its final value) and
/// \[DeviceComissioning\] NodeID = `node_id`, Baudrate = `baud_kbps`.
///
/// A write the EDS cannot hold — an entry it does not have, bytes of the wrong length for its
/// DataType — is not dropped: it is listed in the DCF's \[Comments\] section. Callers that want
/// such a write refused check [`super::Eds::has`] first (`urcan dcf` does).
pub fn write_dcf(eds: &Eds, node_id: u8, baud_kbps: u32, writes: &[(u16, u8, Vec<u8>)]) -> String {
    let mut dcf = eds.clone();
    let mut comments: Vec<String> = Vec::new();
    for (index, sub, bytes) in writes {
        let (index, sub) = (*index, *sub);
        let Some(o) = dcf.objects.get_mut(&index) else {
            comments.push(format!(
                "written but not in the EDS: 0x{index:04X}:{sub:02X} = {}",
                hex(bytes)
            ));
            continue;
        };
        let v = match &mut o.var {
            Some(v) if sub == 0 => Some(v),
            Some(_) => None,
            None => o.subs.get_mut(&sub),
        };
        let Some(v) = v else {
            comments.push(format!(
                "written but not in the EDS: 0x{index:04X}:{sub:02X} = {}",
                hex(bytes)
            ));
            continue;
        };
        match number::bytes_text(v.data_type, bytes) {
            Some(t) => v.parameter_value = Some(t),
            None => comments.push(format!(
                "written with a length {} does not hold: 0x{index:04X}:{sub:02X} = {}",
                v.type_name(),
                hex(bytes)
            )),
        }
    }
    let name = dcf.device_info.product_name.clone();
    let c = dcf.commissioning.get_or_insert_with(Commissioning::default);
    c.node_id = Some(node_id);
    c.baudrate = Some(baud_kbps);
    // The rest of CiA 306's [DeviceComissioning], where the EDS had none: one network, no
    // manager, no LSS serial number.
    c.node_name
        .get_or_insert_with(|| format!("{} node {node_id}", name.as_deref().unwrap_or("CANopen")));
    c.net_number.get_or_insert(0);
    c.network_name.get_or_insert_with(|| "CANopen".to_string());
    c.canopen_manager.get_or_insert(false);
    c.lss_serial_number.get_or_insert(0);
    if !comments.is_empty() {
        let pos = dcf
            .other_sections
            .iter()
            .position(|s| s.name.eq_ignore_ascii_case("Comments"));
        let mut lines: Vec<String> = match pos {
            Some(i) => dcf.other_sections[i]
                .pairs
                .iter()
                .filter(|p| !p.key.eq_ignore_ascii_case("Lines"))
                .map(|p| p.value.clone())
                .collect(),
            None => Vec::new(),
        };
        lines.extend(comments);
        let mut pairs = vec![super::ini::Pair {
            key: "Lines".into(),
            value: lines.len().to_string(),
            line: 0,
        }];
        pairs.extend(
            lines
                .into_iter()
                .enumerate()
                .map(|(k, v)| super::ini::Pair {
                    key: format!("Line{}", k + 1),
                    value: v,
                    line: 0,
                }),
        );
        let s = super::ini::Section {
            name: "Comments".into(),
            line: 0,
            pairs,
        };
        match pos {
            Some(i) => dcf.other_sections[i] = s,
            None => dcf.other_sections.insert(0, s),
        }
    }
    write(&dcf)
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02X}")).collect()
}
