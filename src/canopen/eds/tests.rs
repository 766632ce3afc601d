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
