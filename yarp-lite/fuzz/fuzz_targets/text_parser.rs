//! The text parser and the text line readers on arbitrary bytes: as strings (lossy UTF-8,
//! as the connection readers hand them over), as lines arriving in pieces, and parsed
//! again from what was printed. Any panic is a finding.
#![no_main]
use libfuzzer_sys::fuzz_target;
use yarp_lite::{wire, Bottle};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(b) = Bottle::from_text(&text) {
        let _ = Bottle::from_text(&b.to_text());
    }
    // The same bytes as a text carrier would read them, split where the input says.
    let split = data.first().map_or(0, |&b| b as usize).min(data.len());
    let mut r = wire::TextBottleReader::new(1 << 12);
    for end in [split, data.len()] {
        match r.next_bottle(&data[..end]) {
            Ok(Some((t, _))) => {
                let _ = Bottle::from_text(&t);
                break;
            }
            Ok(None) => {}
            Err(_) => break,
        }
    }
});
