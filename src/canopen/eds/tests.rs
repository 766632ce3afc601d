use super::*;

fn drive_eds() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/drive.eds")).unwrap()
}

#[test]
fn reads_urcans_own_drive() {
    let e = parse(&drive_eds(), "drive.eds").unwrap();
    assert_eq!(e.device_info.vendor_number, Some(0x0055_5243));
    assert_eq!(e.device_info.product_number, Some(0x402));
    assert_eq!(e.device_info.baud_rates, vec![125, 250, 500, 1000]);
    assert_eq!(e.device_info.nr_of_rx_pdo, 4);
    assert!(e.device_info.simple_boot_up_slave);
    assert_eq!(e.mandatory, vec![0x1000, 0x1001, 0x1018]);
    let dt = e.var(0x1000, 0).unwrap();
    assert_eq!(dt.access, AccessType::Const);
    assert_eq!(dt.default_value(1).unwrap(), Value::Unsigned32(0x0002_0192));
    assert!(e.has(0x1018, 4));
    assert!(!e.has(0x1018, 5));
}

/// A minimal valid file with `body` appended (objects must be listed in `list`).
fn file(list: &str, body: &str) -> String {
    format!(
        "[FileInfo]\nFileName=t.eds\n\n[DeviceInfo]\nVendorNumber=0x10\nBaudRate_500=1\n\n\
         [MandatoryObjects]\nSupportedObjects=1\n1=0x1000\n\n\
         [1000]\nParameterName=Device type\nObjectType=0x7\nDataType=0x0007\nAccessType=ro\nDefaultValue=0x00020192\n\n\
         {list}\n{body}"
    )
}

#[test]
fn values_in_every_notation() {
    let e = parse(
        &file(
            "[OptionalObjects]\nSupportedObjects=2\n1=0x1400\n2=0x2000\n",
            "[1400]\nParameterName=RPDO1\nObjectType=0x9\nSubNumber=2\n\n\
             [1400sub0]\nParameterName=n\nDataType=0x0005\nAccessType=RO\nDefaultValue=010\n\n\
             [1400SUB1]\nparametername=COB\nDATATYPE=0x0007\naccesstype=rw\ndefaultvalue=$NODEID+0x200\nPDOMapping=0\n\n\
             [2000]\nParameterName=s\nDataType=0x0009\nAccessType=rww\nDefaultValue=hello world\nPDOMapping=1\n",
        ),
        "t.eds",
    )
    .unwrap();
    assert_eq!(
        e.var(0x1400, 0).unwrap().default_value(5).unwrap(),
        Value::Unsigned8(8)
    );
    assert_eq!(
        e.var(0x1400, 1).unwrap().default_value(5).unwrap(),
        Value::Unsigned32(0x205)
    );
    let s = e.var(0x2000, 0).unwrap();
    assert_eq!(
        s.default_value(1).unwrap(),
        Value::VisibleString("hello world".into())
    );
    assert!(s.pdo_mapping && s.access.writable() && s.access.readable());
    assert_eq!(
        number::value(0x0004, Some("0xFFFFFFFF"), 1).unwrap(),
        Value::Integer32(-1)
    );
    assert_eq!(
        number::value(0x0002, Some("-128"), 1).unwrap(),
        Value::Integer8(-128)
    );
    assert!(number::value(0x0002, Some("128"), 1).is_err());
    assert_eq!(
        number::value(0x0007, Some("7+$NODEID"), 3).unwrap(),
        Value::Unsigned32(10)
    );
    assert_eq!(
        number::value(0x0008, Some("2.5"), 1).unwrap(),
        Value::Real32(2.5)
    );
    assert_eq!(
        number::value(0x000A, Some("0A 1b"), 1).unwrap(),
        Value::OctetString(vec![0x0A, 0x1B])
    );
    assert!(number::integer("09", 1).is_err(), "leading 0 is octal");
}

#[test]
fn listed_but_missing_and_unlisted_objects_name_the_line() {
    let e = parse(
        &file("[OptionalObjects]\nSupportedObjects=1\n1=0x2000\n", ""),
        "t.eds",
    )
    .unwrap_err();
    assert_eq!(e.line, 21, "{e}");
    assert!(e.message.contains("0x2000"), "{e}");
    let e = parse(
        &file(
            "",
            "[2000]\nParameterName=x\nDataType=0x0005\nAccessType=ro\n",
        ),
        "t.eds",
    )
    .unwrap_err();
    assert!(e.message.contains("in none of"), "{e}");
    assert_eq!(
        e.to_string().split(':').nth(1),
        Some(e.line.to_string().as_str())
    );
}

#[test]
fn sub_beyond_sub_number_compact_and_names() {
    let e = parse(
        &file(
            "[OptionalObjects]\nSupportedObjects=1\n1=0x1016\n",
            "[1016]\nParameterName=hb\nObjectType=0x8\nSubNumber=2\n\n\
             [1016sub0]\nParameterName=n\nDataType=0x0005\nAccessType=ro\nDefaultValue=2\n\n\
             [1016sub1]\nParameterName=a\nDataType=0x0007\nAccessType=rw\n\n\
             [1016sub2]\nParameterName=b\nDataType=0x0007\nAccessType=rw\n",
        ),
        "t.eds",
    )
    .unwrap_err();
    assert!(e.message.contains("beyond SubNumber=2"), "{e}");
    let e = parse(
        &file(
            "[OptionalObjects]\nSupportedObjects=1\n1=0x1016\n",
            "[1016]\nParameterName=Consumer heartbeat\nObjectType=0x8\nDataType=0x0007\nAccessType=rw\n\
             DefaultValue=0\nCompactSubObj=3\n\n[1016Name]\nNrOfEntries=1\n2=Second\n\n\
             [1016Value]\nNrOfEntries=1\n1=0x10064\n",
        ),
        "t.eds",
    )
    .unwrap();
    let o = e.object(0x1016).unwrap();
    assert_eq!(o.subs.len(), 4);
    assert_eq!(o.subs[&0].default_value(1).unwrap(), Value::Unsigned8(3));
    assert_eq!(o.subs[&2].name, "Second");
    assert_eq!(o.subs[&1].parameter_value.as_deref(), Some("0x10064"));
    assert_eq!(o.subs[&3].access, AccessType::Rw);
    let again = parse(&write(&e), "t.eds").unwrap();
    assert_eq!(again.object(0x1016).map(|o| o.subs.len()), Some(4));
}

mod props {
    use super::*;
    use proptest::prelude::*;

    /// The object with index `0x2000 + k` for a generated entry.
    fn entry(k: usize, code: u16, text: &str, access: &str, pdo: bool) -> String {
        format!(
            "[{:04X}]\nParameterName=p{k}\nObjectType=0x7\nDataType=0x{code:04X}\nAccessType={access}\n\
             DefaultValue={text}\nPDOMapping={}\n\n",
            0x2000 + k,
            u8::from(pdo)
        )
    }

    proptest! {
        /// An integer written in decimal, hex, octal or relative to $NODEID reads back as the
        /// same value of its type, for every integer type.
        #[test]
        fn integers_in_every_base(v in any::<i64>(), u in any::<u64>(), base in 0u8..5, node in 1u8..=127) {
            for (code, bits, signed) in [
                (0x0002u16, 8u32, true), (0x0003, 16, true), (0x0004, 32, true), (0x0015, 64, true),
                (0x0005, 8, false), (0x0006, 16, false), (0x0007, 32, false), (0x001B, 64, false),
            ] {
                let x: i128 = if signed {
                    i128::from(v) >> (64 - bits)
                } else {
                    i128::from(u >> (64 - bits))
                };
                let text = match base {
                    0 => x.to_string(),
                    1 if x >= 0 => format!("0x{x:X}"),
                    2 if x > 0 => format!("0{x:o}"),
                    3 if x >= i128::from(node) => format!("$NODEID+{}", x - i128::from(node)),
                    4 if x >= i128::from(node) => format!("0x{:x}+$nodeid", x - i128::from(node)),
                    _ => x.to_string(),
                };
                let got = number::value(code, Some(&text), node).unwrap();
                let want = match code {
                    0x0002 => Value::Integer8(x as i8),
                    0x0003 => Value::Integer16(x as i16),
                    0x0004 => Value::Integer32(x as i32),
                    0x0015 => Value::Integer64(x as i64),
                    0x0005 => Value::Unsigned8(x as u8),
                    0x0006 => Value::Unsigned16(x as u16),
                    0x0007 => Value::Unsigned32(x as u32),
                    _ => Value::Unsigned64(x as u64),
                };
                prop_assert_eq!(got, want, "{} as 0x{:04X}", text, code);
                // One past the type's range is an error, never a wrap.
                let over = if signed { (1i128 << (bits - 1)).to_string() } else { (1i128 << bits).to_string() };
                prop_assert!(number::value(code, Some(&over), node).is_err());
            }
        }

        /// The DCF text of a value's wire bytes reads back as the same value.
        #[test]
        fn dcf_text_of_wire_bytes_reads_back(v in any::<i32>(), f in any::<f32>()) {
            for val in [Value::Integer32(v), Value::Unsigned16(v as u16), Value::Integer8(v as i8),
                        Value::Unsigned64(v as u64), Value::Real32(f)] {
                let code = val.data_type().code();
                let t = number::bytes_text(code, &val.to_bytes()).unwrap();
                let back = number::value(code, Some(&t), 1).unwrap();
                if let (Value::Real32(a), Value::Real32(b)) = (&val, &back) {
                    prop_assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
                } else {
                    prop_assert_eq!(back, val);
                }
            }
        }

        /// parse ∘ write is the identity on generated files (but for line numbers).
        #[test]
        fn parse_write_round_trip(
            entries in proptest::collection::vec((0usize..5, any::<u32>(), 0usize..6, any::<bool>(), "[a-z ]{0,12}"), 0..12),
            node in 1u8..=127,
        ) {
            let mut body = String::new();
            let mut list = format!("[ManufacturerObjects]\nSupportedObjects={}\n", entries.len());
            let access = ["ro", "wo", "rw", "rwr", "rww", "const"];
            for (k, (ty, x, a, pdo, s)) in entries.iter().enumerate() {
                let (code, text) = match ty {
                    0 => (0x0007u16, format!("0x{x:X}")),
                    1 => (0x0004, (*x as i32).to_string()),
                    2 => (0x0006, format!("0{:o}", x & 0xFFFF)),
                    3 => (0x0009, s.trim().to_string()),
                    _ => (0x0007, format!("$NODEID+{}", x >> 1)),
                };
                list.push_str(&format!("{}=0x{:04X}\n", k + 1, 0x2000 + k));
                body.push_str(&entry(k, code, &text, access[*a], *pdo));
            }
            let text = file(&list, &body);
            let e = parse(&text, "p.eds").unwrap();
            let again = parse(&write(&e), "p.eds").unwrap();
            let strip = |mut e: Eds| { for o in e.objects.values_mut() { o.line = 0; if let Some(v) = &mut o.var { v.line = 0; } } e };
            let (a, b) = (strip(e), strip(again));
            for (i, o) in &a.objects {
                if let Some(v) = &o.var {
                    prop_assert_eq!(v.default_value(node), b.var(*i, 0).unwrap().default_value(node));
                }
            }
            prop_assert_eq!(a, b);
        }

        /// Arbitrary text — with EDS-looking lines mixed in — is an Eds or an error, never a panic.
        #[test]
        fn never_panics(lines in proptest::collection::vec(prop_oneof![
            "\\[[0-9A-Fa-f]{4}(sub[0-9a-f]{1,2})?\\]",
            "(ParameterName|ObjectType|DataType|AccessType|DefaultValue|SubNumber|CompactSubObj|PDOMapping|SupportedObjects|[0-9])=[0-9a-fx$NODEI+]{0,8}",
            "\\[(FileInfo|DeviceInfo|MandatoryObjects|OptionalObjects|DummyUsage|[0-9A-F]{4}(Name|Value|ObjectLinks))\\]",
            any::<String>(),
        ], 0..40)) {
            let text = lines.join("\n");
            let _ = parse(&text, "f.eds");
            let _ = parse(&file("", &text), "f.eds");
        }
    }
}

/// A CompactSubObj array with names, values and links survives write → parse.
#[test]
fn compact_dcf_seed_round_trips() {
    let t = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fuzz/seeds/eds_reader/compact.dcf"
    ))
    .unwrap();
    let e = parse(&t, "c").unwrap();
    let o = e.object(0x1016).unwrap();
    assert_eq!(o.links, vec![0x1008]);
    assert_eq!(
        o.subs[&1].configured_value(5).unwrap(),
        Value::Unsigned32(0x10064)
    );
    assert_eq!(
        o.subs[&3].configured_value(5).unwrap(),
        Value::Unsigned32(0x105)
    );
    assert_eq!(e.commissioning.as_ref().and_then(|c| c.node_id), Some(5));
    let a = parse(&write(&e), "c").unwrap();
    let strip = |mut e: Eds| {
        for o in e.objects.values_mut() {
            o.line = 0;
            o.var.iter_mut().for_each(|v| v.line = 0);
            o.subs.values_mut().for_each(|v| v.line = 0);
        }
        e
    };
    assert_eq!(strip(a), strip(e));
}

#[test]
fn a_dotted_file_version_is_kept_with_a_warning_and_garbage_is_refused() {
    let text = file("", "").replace("FileName=t.eds\n", "FileName=t.eds\nFileVersion=1.0\n");
    let e = parse(&text, "t.eds").unwrap();
    assert_eq!(e.warnings.len(), 1, "{:?}", e.warnings);
    let w = e.warnings[0].to_string();
    assert!(
        w.starts_with("t.eds:3:") && w.contains("FileVersion=1.0"),
        "{w}"
    );
    assert!(e
        .file_info
        .pairs
        .contains(&("FileVersion".to_string(), "1.0".to_string())));
    for bad in ["one", "1..0", "1.0a", "256"] {
        let text = file("", "").replace(
            "FileName=t.eds\n",
            &format!("FileName=t.eds\nFileRevision={bad}\n"),
        );
        let err = parse(&text, "t.eds").unwrap_err().to_string();
        assert!(
            err.starts_with("t.eds:3:") && err.contains("FileRevision"),
            "{bad}: {err}"
        );
    }
}

#[test]
fn a_boolean_is_0_1_true_or_false() {
    for (text, want) in [("0", false), ("1", true), ("false", false), ("TRUE", true)] {
        assert_eq!(
            super::number::value(0x0001, Some(text), 1),
            Ok(Value::Boolean(want)),
            "{text}"
        );
    }
    assert!(super::number::value(0x0001, Some("maybe"), 1).is_err());
    assert!(super::number::check(0x0001, "false", 1).is_ok());
    assert!(super::number::check(0x0001, "2", 1).is_err());
}
