//! SDO conformance (CiA 301 §7.2.4): every abort code the server and the client send for a
//! broken or refused transfer, byte for byte on the wire. The server runs over a real
//! [`ObjectDictionary`] (the one the emulated drives use), the client against scripted server
//! frames.

use urcan::canopen::abort::AbortCode;
use urcan::canopen::od::{Access, Entry, Object, ObjectDictionary, Value};
use urcan::canopen::sdo::codec::crc16;
use urcan::canopen::sdo::{ClientStep, ObjectAccess, SdoClient, SdoError, SdoServer};
use urcan::canopen::CanFrame;
use urcan::canopen::Monotonic;

/// An instant `us` µs after time 0.
fn at(us: u64) -> Monotonic {
    Monotonic::from_micros(us)
}

/// `"605#4008100000000000"` → frame.
fn frame(s: &str) -> CanFrame {
    let (id, data) = s.split_once('#').unwrap();
    let data: Vec<u8> = (0..data.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
        .collect();
    CanFrame::new(u16::from_str_radix(id, 16).unwrap(), &data).unwrap()
}

fn strs(frames: &[CanFrame]) -> Vec<String> {
    frames.iter().map(|f| f.to_string()).collect()
}

/// An abort from the server (0x585) or the client (0x605) for `index:sub` with `code`.
fn abort(cob: u16, index: u16, sub: u8, code: u32) -> String {
    let i = index.to_le_bytes();
    let c = code.to_le_bytes();
    format!(
        "{cob:03X}#80{:02X}{:02X}{sub:02X}{:02X}{:02X}{:02X}{:02X}",
        i[0], i[1], c[0], c[1], c[2], c[3]
    )
}

struct Od(ObjectDictionary);

impl ObjectAccess for Od {
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
        self.0.read(index, sub)
    }
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        self.0.write(index, sub, data)
    }
}

fn od() -> Od {
    let mut od = ObjectDictionary::new();
    let var = |name: &'static str, access, v| Object::var(Entry::new(name, access, v));
    od.insert(
        0x1008,
        var(
            "Device name",
            Access::Ro,
            Value::VisibleString("urcan joint".into()),
        ),
    );
    od.insert(0x6040, var("Controlword", Access::Rw, Value::Unsigned16(0)));
    od.insert(0x6041, var("Statusword", Access::Ro, Value::Unsigned16(0)));
    od.insert(0x2000, var("Password", Access::Wo, Value::Unsigned32(0)));
    od.insert(0x2001, var("Enable", Access::Rw, Value::Boolean(false)));
    od.insert(0x2002, var("Blob", Access::Rw, Value::Domain(vec![0; 3])));
    od.insert(
        0x6072,
        Object::var(
            Entry::new("Max torque", Access::Rw, Value::Unsigned16(1000))
                .limits(Some(Value::Unsigned16(10)), Some(Value::Unsigned16(3000))),
        ),
    );
    Od(od)
}

/// One request to a fresh server at time 0; the answer frames.
fn ask(s: &mut SdoServer, od: &mut Od, req: &str, now: Monotonic) -> Vec<String> {
    strs(&s.handle(&frame(req), now, od).frames)
}

#[test]
fn server_aborts_an_unknown_command_specifier_with_05040001() {
    let (mut s, mut od) = (SdoServer::new(5).unwrap(), od());
    let got = ask(&mut s, &mut od, "605#E040600000000000", at(0));
    assert_eq!(got.len(), 1);
    assert!(
        got[0].starts_with("585#80") && got[0].ends_with("01000405"),
        "{got:?}"
    );
    // A segment with no transfer running: the same code.
    let got = ask(&mut s, &mut od, "605#6000000000000000", at(1));
    assert!(got[0].ends_with("01000405"), "{got:?}");
}

#[test]
fn server_aborts_a_toggle_error_with_05030000() {
    let (mut s, mut od) = (SdoServer::new(5).unwrap(), od());
    let got = ask(&mut s, &mut od, "605#4008100000000000", at(0));
    assert_eq!(got, ["585#410810000B000000"]);
    // First segment must carry t = 0.
    let got = ask(&mut s, &mut od, "605#7000000000000000", at(1));
    assert_eq!(got, [abort(0x585, 0x1008, 0, 0x0503_0000)]);
    assert!(!s.is_busy());
}

#[test]
fn server_abandons_a_stalled_transfer_after_its_timeout_with_05040000() {
    let (mut s, mut od) = (SdoServer::new(5).unwrap(), od());
    ask(&mut s, &mut od, "605#4008100000000000", at(0));
    assert!(s.is_busy());
    assert!(s.poll(at(999_999)).frames.is_empty());
    let step = s.poll(at(1_000_000));
    assert_eq!(strs(&step.frames), [abort(0x585, 0x1008, 0, 0x0504_0000)]);
    assert!(!s.is_busy());
    // The abandoned transfer is gone: its next segment is answered as unexpected.
    let got = ask(&mut s, &mut od, "605#6000000000000000", at(1_000_001));
    assert!(got[0].ends_with("01000405"), "{got:?}");
}

#[test]
fn server_aborts_an_invalid_block_size_with_05040002() {
    for blksize in ["00", "80", "FF"] {
        let (mut s, mut od) = (SdoServer::new(5).unwrap(), od());
        let got = ask(
            &mut s,
            &mut od,
            &format!("605#A4081000{blksize}000000"),
            at(0),
        );
        assert_eq!(got.len(), 1, "{blksize}: {got:?}");
        assert!(
            got[0].starts_with("585#80") && got[0].ends_with("02000405"),
            "{blksize}: {got:?}"
        );
    }
}

#[test]
fn server_aborts_a_block_crc_error_with_05040004() {
    let (mut s, mut od) = (SdoServer::new(5).unwrap(), od());
    assert_eq!(
        ask(&mut s, &mut od, "605#C602200003000000", at(0)),
        ["585#A40220007F000000"]
    );
    assert_eq!(
        ask(&mut s, &mut od, "605#8101020300000000", at(1)),
        ["585#A2017F0000000000"]
    );
    // n = 4 unused bytes: 0xC1 | 4 << 2 = 0xD1; the right CRC would be crc16(01 02 03).
    let bad = crc16(&[1, 2, 3]) ^ 0xFFFF;
    let b = bad.to_le_bytes();
    let got = ask(
        &mut s,
        &mut od,
        &format!("605#D1{:02X}{:02X}0000000000", b[0], b[1]),
        at(2),
    );
    assert_eq!(got, [abort(0x585, 0x2002, 0, 0x0504_0004)]);
    assert_eq!(od.0.read(0x2002, 0).unwrap(), vec![0, 0, 0], "not stored");
}

#[test]
fn server_aborts_dictionary_refusals_with_their_codes() {
    let cases: &[(&str, u16, u8, u32)] = &[
        // Upload of a missing object / sub-index.
        ("605#4000500000000000", 0x5000, 0, 0x0602_0000),
        ("605#4040600100000000", 0x6040, 1, 0x0609_0011),
        // Write to a read-only object, read of a write-only one.
        ("605#2B41600001000000", 0x6041, 0, 0x0601_0002),
        ("605#4000200000000000", 0x2000, 0, 0x0601_0001),
        // u16 object: 3 bytes (too high), 1 byte (too low).
        ("605#2740600001020300", 0x6040, 0, 0x0607_0012),
        ("605#2F40600001000000", 0x6040, 0, 0x0607_0013),
        // Boolean 2: invalid value; limits 10..=3000: 4000 too high, 5 too low.
        ("605#2F01200002000000", 0x2001, 0, 0x0609_0030),
        ("605#2B726000A00F0000", 0x6072, 0, 0x0609_0031),
        ("605#2B72600005000000", 0x6072, 0, 0x0609_0032),
    ];
    for (req, index, sub, code) in cases {
        let (mut s, mut od) = (SdoServer::new(5).unwrap(), od());
        let got = ask(&mut s, &mut od, req, at(0));
        assert_eq!(got, [abort(0x585, *index, *sub, *code)], "{req}");
    }
    // Nothing refused was stored.
    let (mut s, mut od) = (SdoServer::new(5).unwrap(), od());
    ask(&mut s, &mut od, "605#2B726000A00F0000", at(0));
    assert_eq!(od.0.read(0x6072, 0).unwrap(), 1000u16.to_le_bytes());
}

#[test]
fn server_aborts_a_segmented_length_mismatch_with_06070010() {
    let (mut s, mut od) = (SdoServer::new(5).unwrap(), od());
    // Announces 9 bytes, sends 7 and claims the last segment.
    assert_eq!(
        ask(&mut s, &mut od, "605#2102200009000000", at(0)),
        ["585#6002200000000000"]
    );
    let got = ask(&mut s, &mut od, "605#0101020304050607", at(1));
    assert_eq!(got, [abort(0x585, 0x2002, 0, 0x0607_0010)]);
}

// ---- client ----

fn completion_err(step: &ClientStep) -> SdoError {
    assert_eq!(step.completions.len(), 1, "{step:?}");
    step.completions[0].result.clone().unwrap_err()
}

#[test]
fn client_aborts_an_unknown_command_specifier_with_05040001() {
    let mut c = SdoClient::new();
    c.start_upload(5, 0x1008, 0, at(0)).unwrap();
    let step = c.handle(&frame("585#E008100000000000"), at(1));
    assert_eq!(strs(&step.frames), [abort(0x605, 0x1008, 0, 0x0504_0001)]);
    assert!(matches!(completion_err(&step), SdoError::Protocol { .. }));
}

#[test]
fn client_aborts_a_toggle_error_with_05030000() {
    let mut c = SdoClient::new();
    c.start_upload(5, 0x1008, 0, at(0)).unwrap();
    let step = c.handle(&frame("585#410810000B000000"), at(1));
    assert_eq!(strs(&step.frames), ["605#6000000000000000"]);
    // Segment with t = 1 where t = 0 is due.
    let step = c.handle(&frame("585#10757263616E206A"), at(2));
    assert_eq!(strs(&step.frames), [abort(0x605, 0x1008, 0, 0x0503_0000)]);
    assert!(matches!(completion_err(&step), SdoError::Protocol { .. }));
}

#[test]
fn client_aborts_on_its_own_timeout_and_never_resends_a_write() {
    let mut c = SdoClient::new();
    let first = c
        .start_download(5, 0x6040, 0, &[0x0F, 0x00], at(0))
        .unwrap()
        .to_string();
    assert_eq!(first, "605#2B4060000F000000");
    assert!(c.poll(at(499_999)).frames.is_empty());
    let step = c.poll(at(500_000));
    assert_eq!(strs(&step.frames), [abort(0x605, 0x6040, 0, 0x0504_0000)]);
    let e = completion_err(&step);
    assert!(matches!(e, SdoError::Timeout { node: 5, .. }), "{e}");
    assert!(!e.is_device_answer());
    // The write may have been applied: the client says so, and does not repeat it by itself.
    assert!(step.completions[0].download && step.completions[0].write_in_doubt());
    assert!(!c.is_busy(5));
    for t in [600_000, 1_000_000, 10_000_000] {
        let step = c.poll(at(t));
        assert!(step.frames.is_empty() && step.completions.is_empty());
    }
    assert_eq!(c.next_deadline(), None);
    // A timed-out read is no write in doubt; neither is a write the device refused.
    c.start_upload(5, 0x6040, 0, at(20_000_000)).unwrap();
    let step = c.poll(at(20_500_000));
    assert!(!step.completions[0].download && !step.completions[0].write_in_doubt());
    c.start_download(5, 0x6040, 0, &[0x0F, 0x00], at(30_000_000))
        .unwrap();
    let step = c.handle(
        &frame(&abort(0x585, 0x6040, 0, 0x0609_0030)),
        at(30_000_001),
    );
    assert!(step.completions[0].download && !step.completions[0].write_in_doubt());
}

#[test]
fn client_aborts_an_invalid_block_size_with_05040002() {
    let mut c = SdoClient::new();
    c.start_block_download(5, 0x2002, 0, &[1, 2, 3], at(0))
        .unwrap();
    // The server's initiate response asks for block size 0.
    let step = c.handle(&frame("585#A402200000000000"), at(1));
    assert_eq!(strs(&step.frames), [abort(0x605, 0x2002, 0, 0x0504_0002)]);
    assert!(matches!(completion_err(&step), SdoError::Protocol { .. }));
}

#[test]
fn client_aborts_a_block_crc_error_with_05040004() {
    let mut c = SdoClient::new();
    c.start_block_upload(5, 0x2002, 0, at(0)).unwrap();
    // Initiate response: CRC supported, size 3.
    let step = c.handle(&frame("585#C602200003000000"), at(1));
    assert_eq!(strs(&step.frames), ["605#A300000000000000"]);
    let step = c.handle(&frame("585#8101020300000000"), at(2));
    assert_eq!(strs(&step.frames).len(), 1);
    assert!(strs(&step.frames)[0].starts_with("605#A201"), "{step:?}");
    let bad = (crc16(&[1, 2, 3]) ^ 0xFFFF).to_le_bytes();
    let end = format!("585#D1{:02X}{:02X}0000000000", bad[0], bad[1]);
    let step = c.handle(&frame(&end), at(3));
    assert_eq!(strs(&step.frames), [abort(0x605, 0x2002, 0, 0x0504_0004)]);
    assert!(matches!(completion_err(&step), SdoError::Protocol { .. }));
}

#[test]
fn client_reports_device_aborts_with_their_codes_and_answers_none() {
    for code in [
        0x0602_0000u32,
        0x0609_0011,
        0x0601_0002,
        0x0601_0001,
        0x0607_0010,
        0x0607_0012,
        0x0607_0013,
        0x0609_0030,
        0x0609_0031,
        0x0609_0032,
    ] {
        let mut c = SdoClient::new();
        c.start_download(5, 0x6072, 0, &[0xA0, 0x0F], at(0))
            .unwrap();
        let step = c.handle(&frame(&abort(0x585, 0x6072, 0, code)), at(1));
        assert!(step.frames.is_empty(), "an abort is never answered");
        match completion_err(&step) {
            SdoError::Aborted {
                node: 5,
                index: 0x6072,
                sub: 0,
                code: got,
            } => {
                assert_eq!(got.as_u32(), code)
            }
            e => panic!("{code:08X}: {e}"),
        }
    }
}
