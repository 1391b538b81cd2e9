//! codecs::fuzz::scip under libFuzzer (the property's doc says what it checks).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = codecs::fuzz::scip(&mut arbitrary::Unstructured::new(data));
});
