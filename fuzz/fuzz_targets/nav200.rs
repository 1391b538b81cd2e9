//! codecs::fuzz::nav200 under libFuzzer (the property's doc says what it checks).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = codecs::fuzz::nav200(&mut arbitrary::Unstructured::new(data));
});
