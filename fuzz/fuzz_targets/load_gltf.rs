//! Fuzz target: arbitrary bytes read as glTF JSON or GLB must load or be refused, never panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    // The content decides between JSON and GLB; the folder does not exist, so no external
    // buffer can resolve to a real file.
    let _ = sample_mesh_io::load_bytes(std::path::Path::new("/nonexistent-fuzz-dir/input.gltf"), data);
});
