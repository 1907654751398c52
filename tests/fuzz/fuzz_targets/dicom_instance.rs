#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The check catches a pixel decoder's panic and refuses the file; the
    // fuzzer's own hook would abort on it before it is caught, so a quiet
    // hook takes its place. A panic nothing catches is still a crash.
    static QUIET: std::sync::Once = std::sync::Once::new();
    QUIET.call_once(|| std::panic::set_hook(Box::new(|_| {})));
    let _ = ctaflow::fuzz::dicom_instance(data);
});
