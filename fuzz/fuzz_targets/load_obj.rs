//! Fuzz target: arbitrary bytes read as a .obj file must load or be refused, never panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    // A folder that does not exist: no external reference can resolve to a real file.
    let _ = sample_mesh_io::load_bytes(std::path::Path::new("/nonexistent-fuzz-dir/input.obj"), data);
});
