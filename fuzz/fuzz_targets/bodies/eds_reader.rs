// The body of the `eds_reader` fuzz target, shared with tests/fuzz_seeds.rs (which runs it
// over fuzz/seeds/eds_reader on the stable toolchain).

use urcan::canopen::eds;

/// `e` without line numbers and warnings (what a rewritten file cannot keep). A SubNumber
/// read with a warning (fewer sub-index sections than it says) is written as the count of the
/// sections, which is what it reads back as.
fn without_lines(mut e: eds::Eds) -> eds::Eds {
    e.warnings.clear();
    for o in e.objects.values_mut() {
        o.sub_number = o.sub_number.map(|_| o.subs.len() as u8);
    }
    for s in &mut e.other_sections {
        s.line = 0;
        s.pairs.iter_mut().for_each(|p| p.line = 0);
    }
    for o in e.objects.values_mut() {
        o.line = 0;
        o.var.iter_mut().for_each(|v| v.line = 0);
        o.subs.values_mut().for_each(|v| v.line = 0);
    }
    e
}

pub fn eds_reader(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match eds::parse(text, "fuzz.eds") {
        Ok(e) => {
            for o in e.objects.values() {
                for v in o.var.iter().chain(o.subs.values()) {
                    let _ = v.default_value(1);
                    let _ = v.configured_value(127);
                    let _ = v.low_value(5);
                    let _ = v.high_value(5);
                }
                if let Some(n) = o.sub_number {
                    // Never more sections than SubNumber (an error); fewer only with a warning
                    // naming the object (a real drive's DCF has them).
                    let n = usize::from(n);
                    assert!(o.subs.len() <= n, "0x{:04X}", o.index);
                    let named = format!("[{:04X}] SubNumber=", o.index);
                    assert!(
                        o.subs.len() == n
                            || e.warnings.iter().any(|w| w.to_string().contains(&named)),
                        "0x{:04X}: {} of {n} sub-indices without a warning",
                        o.index,
                        o.subs.len()
                    );
                }
            }
            let written = eds::write(&e);
            let again = eds::parse(&written, "fuzz.eds")
                .unwrap_or_else(|x| panic!("the written EDS does not read: {x}\n{written}"));
            assert!(without_lines(again) == without_lines(e), "write/parse changed the EDS");
        }
        Err(e) => {
            assert_eq!(e.file, "fuzz.eds");
            let lines = text.split('\n').count();
            assert!(e.line >= 1 && e.line <= lines, "line {} of {lines}: {e}", e.line);
        }
    }
}
