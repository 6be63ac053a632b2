#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| amg_fuzz::targets::movingai(data));
