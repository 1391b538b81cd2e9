//! sequencer::fuzz: arbitrary valid inputs to the core, and checkpoint bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut u = arbitrary::Unstructured::new(data);
    let _ = match u.arbitrary::<bool>() {
        Ok(true) => sequencer::fuzz::inputs(&mut u),
        _ => sequencer::fuzz::checkpoint(&mut u),
    };
});
