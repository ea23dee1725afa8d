//! The loader on arbitrary bytes, as a bake reads a file: it returns a scene or an error, never
//! panics, hangs or aborts, and a scene it returns holds only what the later stages rely on.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

fn input_path() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("bake-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("input.gltf")
    })
}

fuzz_target!(|data: &[u8]| {
    let path = input_path();
    std::fs::write(path, data).unwrap();
    if let Ok(scene) = bake::load_scene(path) {
        for inst in &scene.instances {
            assert!(inst.indices.len() % 3 == 0);
            assert!(inst.indices.iter().all(|&i| (i as usize) < inst.positions.len()));
            assert!(inst.positions.iter().all(|p| p.is_finite()));
            assert!(scene.materials.get(inst.material).is_some());
        }
        for m in &scene.materials {
            assert!(m.albedo.is_finite() && m.emission.is_finite());
        }
    }
});
