//! action::fuzz::commands: arbitrary valid commands and samples to the action core.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = action::fuzz::commands(&mut arbitrary::Unstructured::new(data));
});
